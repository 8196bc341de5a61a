"""The two agents that the training loop runs: HDRePReL and the end-to-end DQN baseline.

Both are an ``Agent`` (hdreprel.agents.protocol): the one interface the run loop,
evaluation, checkpoints and the watching tools use, whose ``greedy`` policy is a
``Controller``. Both act on the raw hybrid observation ``{"image", "objects"}`` and the
facts in ``info``, store their own transitions (``observe`` takes each environment
``Step``), and train in batch mode when the loop asks. A *learner* is a double DQN with its
replay buffer (hdreprel.agents.learners). HDRePReL keeps one learner per *lifted* option
(a ``LiftedOption``; taxi: pick/1, drop/1) and feeds it the option's abstract state; the
executor (Prolog plans, terminations, replanning) decides which option acts and what
reward it earns (paper Def. 2). The baseline is one learner on the image and the whole
object vector, with the environment's reward.

Each switch of ours is a part built once from the config, not a branch in the agent:

- ``latents`` (``AgentConfig.ground_latents``): a grounding network's reading of the image
  joins the inputs, or nothing does (hdreprel.agents.latents);
- ``experience`` (``AgentConfig.all_groundings``, ``AgentConfig.hindsight``): the sources
  that turn each step into transitions: the running option's own, those of the other
  groundings that could have run, hindsight subgoals (hdreprel.agents.experience);
- the argument marks (``AgentConfig.argument_marks``): a piece of each option's input
  (hdreprel.agents.inputs).

Greedy actions keep to the environment's ``info["action_mask"]`` when the caller passes it
(``AgentConfig.mask_noops``).
"""

from hdreprel.agents.controller import Controller, Observation, PolicyInput, Step
from hdreprel.agents.dqn_agent import DQNAgent, GreedyDQN
from hdreprel.agents.hdreprel_agent import GreedyHDRePReL, HDRePReLAgent
from hdreprel.agents.latents import make_grounder
from hdreprel.agents.learners import Learner, greedy_actions
from hdreprel.agents.options import LiftedOption, MalformedOptionError
from hdreprel.agents.protocol import Agent, SteppedAgent

__all__ = [
    "Agent",
    "Controller",
    "DQNAgent",
    "GreedyDQN",
    "GreedyHDRePReL",
    "HDRePReLAgent",
    "Learner",
    "LiftedOption",
    "MalformedOptionError",
    "Observation",
    "PolicyInput",
    "Step",
    "SteppedAgent",
    "greedy_actions",
    "make_grounder",
]
