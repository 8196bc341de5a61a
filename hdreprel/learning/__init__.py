"""The learning code, the only torch code of the package: the networks of Table I, replay
buffers, the double-DQN learner, the grounding network of the latent predicates, dtypes."""
