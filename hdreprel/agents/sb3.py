"""Stable-Baselines3's DQN and PPO as agents of this package: a thin adapter, SB3 does the
learning.

``sb3-dqn`` and ``sb3-ppo`` see what the DQN baseline sees (the image and the whole object
vector) through the network of the paper's Table I: the CNN of our learners
(hdreprel.learning.nets.ImageEncoder, the config's ``channels``) as SB3's features extractor,
joined with the object vector, and the config's ``hidden`` widths as SB3's ``net_arch``.
What the config says and SB3 has a keyword for is passed on (``sb3_keywords``; the table in
docs/training.md); the ``sb3`` setting adds any other constructor keyword of SB3's class.
SB3's own ``learn`` trains it (hdreprel.runs.library drives it); evaluation, ``hdreprel
eval`` and ``explain`` act greedily through ``SB3Greedy``, on every action: SB3's learners
know no action mask.
"""

from __future__ import annotations

import inspect
import io
import math
import types
import typing
from collections.abc import Iterable
from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv

from hdreprel.agents.controller import Image, Observation, PolicyInput, Step, Vector
from hdreprel.agents.executor import OptionStep
from hdreprel.agents.options import LiftedOption
from hdreprel.agents.readback import InputReading
from hdreprel.config import TrainConfig
from hdreprel.config_checks import sb3_settings
from hdreprel.errors import ConfigError
from hdreprel.knowledge import Option
from hdreprel.learning.nets import ImageEncoder

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"sb3-dqn": DQN, "sb3-ppo": PPO}
"""The SB3 class of each sb3-* agent."""
LOSSES = {
    "sb3-dqn": {"q": "train/loss"},
    "sb3-ppo": {
        "policy": "train/policy_gradient_loss",
        "value": "train/value_loss",
        "entropy": "train/entropy_loss",
    },
}
"""Each agent's losses (metrics.csv's ``loss_<name>``) and the SB3 logger key of each."""
SET_BY_ADAPTER = frozenset(
    ("policy", "env", "seed", "device", "verbose", "policy_kwargs", "tensorboard_log",
     "_init_setup_model")
)  # fmt: skip
"""Constructor keywords the adapter sets itself: no ``sb3`` setting may give them."""


class HybridExtractor(BaseFeaturesExtractor):
    """The paper's input pre-processor as SB3's features extractor: the image through our
    learners' CNN, its embedding joined with the whole object vector (as the DQN baseline's
    network joins them)."""

    def __init__(self, observation_space: gymnasium.spaces.Dict, channels: tuple[int, ...]):
        image, objects = observation_space["image"], observation_space["objects"]
        assert image.shape is not None and objects.shape is not None
        encoder = ImageEncoder(tuple(image.shape), channels)  # type: ignore[arg-type]
        super().__init__(observation_space, encoder.out_dim + int(objects.shape[0]))
        self.encoder = encoder

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat((self.encoder(observations["image"]), observations["objects"]), dim=1)


def parse_settings(text: str) -> dict[str, Any]:
    """The ``sb3`` setting's ``KEY=VALUE,...`` pairs (``hdreprel.config_checks.sb3_settings``:
    each value a Python literal or a bare word, no key twice); a ConfigError names the pair
    at fault."""
    return sb3_settings(text)


def check_setting(algorithm: type[BaseAlgorithm], key: str, value: Any) -> Any:
    """``value`` as ``algorithm``'s constructor takes keyword ``key``, checked against the
    keyword's annotation (an int, a float, a bool, a string, None, a tuple or a dict, or a
    union of them; a float without a fraction does for an int, as ``4e5`` does for an integer
    flag); a ConfigError names the key, the value and what it needs. A keyword whose
    annotation names no such type (a class, a callable) takes no value a literal can give."""
    annotation = inspect.signature(algorithm.__init__).parameters[key].annotation
    if annotation is inspect.Parameter.empty or annotation is Any:
        return value
    for kind in _alternatives(annotation):
        ok, taken = _takes(kind, value)
        if ok:
            return taken
    raise ConfigError(
        "sb3",
        f"config sb3: {key}={value!r} is not a value {algorithm.__name__} takes: expected "
        f"{_spelled(annotation)}",
    )


def _alternatives(annotation: Any) -> tuple[Any, ...]:
    """The types a union annotation (``int | None``, ``Union[float, str]``) allows."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def _takes(kind: Any, value: Any) -> tuple[bool, Any]:
    """Whether ``value`` is of the one type ``kind``, and the value as that type takes it."""
    origin = typing.get_origin(kind) or kind
    if kind is None or kind is type(None):
        return value is None, value
    if origin is bool:
        return isinstance(value, bool), value
    if origin is int:
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            return True, int(value)  # 4e5, as the integer flags take it
        return isinstance(value, int) and not isinstance(value, bool), value
    if origin is float:
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        return number and math.isfinite(value), value
    if origin is str:
        return isinstance(value, str), value
    if origin is tuple:
        args = typing.get_args(kind)
        if not isinstance(value, (tuple, list)) or len(value) != len(args):
            return False, value
        taken = [_takes(a, v) for a, v in zip(args, value, strict=True)]
        return all(ok for ok, _ in taken), tuple(v for _, v in taken)
    if origin in (dict, list):
        return isinstance(value, origin), value
    return False, value  # a class, a callable: no literal is one


def _spelled(annotation: Any) -> str:
    """An annotation in words: ``an integer``, ``a number or None``."""
    words = {
        bool: "True or False", int: "an integer", float: "a number", str: "a string",
        type(None): "None", dict: "a dict", list: "a list", tuple: "a tuple",
    }  # fmt: skip
    named = [
        words.get(typing.get_origin(k) or k, getattr(k, "__name__", str(k)))
        for k in _alternatives(annotation)
    ]
    return " or ".join(dict.fromkeys(named))


def sb3_keywords(config: TrainConfig) -> dict[str, Any]:
    """The constructor keywords of ``config``'s SB3 class: the settings the config shares
    with it, then the ``sb3`` setting's own over them. A ConfigError names an ``sb3`` key
    the class does not take or the adapter sets itself, or a value of the wrong type
    (``check_setting``), so that ``train`` and ``experiment --check`` refuse it before any
    folder is made (``hdreprel.runs.memory`` reads the sizes from here), not SB3 mid-run."""
    agent, learner, run = config.agent, config.learner, config.run
    shared: dict[str, Any] = {"learning_rate": learner.lr, "gamma": learner.gamma}
    if run.agent == "sb3-dqn":  # the settings of our DQN baseline, where DQN has them
        shared |= {
            "buffer_size": learner.buffer_size,
            "learning_starts": run.learning_starts,
            "batch_size": learner.batch_size,
            "tau": learner.target_tau,
            "target_update_interval": 1,  # Polyak after every update, as our learners do
            "train_freq": (run.collect_steps, "step"),
            "gradient_steps": max(1, round(run.collect_steps * run.updates_per_step)),
            "exploration_initial_eps": agent.epsilon_start,
            "exploration_final_eps": agent.epsilon_end,
            "exploration_fraction": min(1.0, agent.epsilon_decay_steps / run.steps),
            "max_grad_norm": learner.grad_clip if learner.grad_clip is not None else 1e10,
        }
    algorithm = ALGORITHMS[run.agent]
    accepted = set(inspect.signature(algorithm.__init__).parameters) - SET_BY_ADAPTER - {"self"}
    given = parse_settings(agent.sb3)
    for key in given:
        if key not in accepted:
            why = "the adapter sets it" if key in SET_BY_ADAPTER else "no such keyword"
            raise ConfigError(
                "sb3",
                f"config sb3: {key!r} is not a setting of {algorithm.__name__} ({why}); its "
                f"settings: {', '.join(sorted(accepted))}",
            )
        given[key] = check_setting(algorithm, key, given[key])
    return shared | given


def build_model(config: TrainConfig, env: gymnasium.Env[Any, Any]) -> BaseAlgorithm:
    """A new SB3 model of ``config`` on ``env`` (seeded with the run's seed); a ConfigError
    for settings SB3 refuses."""
    keywords = sb3_keywords(config)
    hidden = list(config.learner.hidden)
    net_arch: Any = hidden if config.run.agent == "sb3-dqn" else {"pi": hidden, "vf": hidden}
    policy_kwargs = {
        "features_extractor_class": HybridExtractor,
        "features_extractor_kwargs": {"channels": tuple(config.learner.channels)},
        "net_arch": net_arch,
    }
    try:
        return ALGORITHMS[config.run.agent](
            "MultiInputPolicy",
            DummyVecEnv([lambda: env]),
            seed=config.run.seed,
            device="cpu",
            verbose=0,
            policy_kwargs=policy_kwargs,
            **keywords,
        )
    except (TypeError, ValueError, AssertionError) as e:
        raise ConfigError("sb3", f"config sb3: {type(e).__name__}: {e}") from e


class SB3Scores:
    """An SB3 policy's action scores for a batch of inputs: DQN's Q-values, PPO's action
    logits; its greedy action is the highest (``predict(deterministic=True)``'s)."""

    def __init__(self, agent: SB3Agent) -> None:
        self.agent = agent

    @property
    def score_name(self) -> str:
        return "Q-values" if isinstance(self.agent.model, DQN) else "logits"

    def action_scores(self, images: list[Image | None], vectors: list[Vector]) -> torch.Tensor:
        policy = self.agent.model.policy
        obs = {"image": np.stack(images), "objects": np.stack(vectors)}  # type: ignore[arg-type]
        with torch.no_grad():
            tensor, _ = policy.obs_to_tensor(obs)
            if isinstance(self.agent.model, DQN):
                scores: torch.Tensor = self.agent.model.q_net(tensor)
            else:
                distribution = policy.get_distribution(tensor).distribution  # type: ignore[operator]
                scores = distribution.logits
        return scores


class SB3Greedy:
    """An SB3 agent's greedy policy (a ``Controller``): no plan, no options, every action."""

    gave_up = False
    plan: tuple[Option, ...] = ()
    running = None
    replans = None

    def __init__(self, scores: SB3Scores) -> None:
        self.scores = scores

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        pass

    def policy_input(self, obs: Observation) -> PolicyInput:
        return self.scores, obs["image"], obs["objects"]

    def observe(self, step: Step) -> OptionStep | None:
        return None

    def read_input(self, vector: Vector, facts: Iterable[str]) -> InputReading:
        return (), ()  # the whole vector, read as no option's literals


class SB3Agent:
    """An sb3-* agent (an ``Agent``): the SB3 model of its config on its environment.

    Its checkpoint state is SB3's own save (the model, its optimizer, its counters and
    schedules, the observation it stands at), DQN's replay buffer by SB3's own
    ``save_replay_buffer``, and the generators SB3 explores and samples with (numpy's global
    one, the action space's)."""

    domain = None
    lifted_options: tuple[LiftedOption, ...] = ()
    untrained: frozenset[str] = frozenset()
    grounder = None
    replans = None

    def __init__(self, config: TrainConfig, env: gymnasium.Env[Any, Any]) -> None:
        self.config = config
        self.model = build_model(config, env)
        self._scores = SB3Scores(self)

    @property
    def loss_names(self) -> tuple[str, ...]:
        return tuple(LOSSES[self.config.run.agent])

    def losses(self) -> dict[str, float]:
        """The losses SB3 logged at its last training phase, by our names."""
        logged = self.model.logger.name_to_value
        keys = LOSSES[self.config.run.agent]
        return {name: float(logged[key]) for name, key in keys.items() if key in logged}

    def greedy(self) -> SB3Greedy:
        return SB3Greedy(self._scores)

    def attach(self, env: gymnasium.Env[Any, Any]) -> None:
        """Train in ``env`` (the run's, restored from a checkpoint) where the model stands."""
        self.model.set_env(DummyVecEnv([lambda: env]), force_reset=False)

    def state_dict(self) -> dict[str, Any]:
        model = io.BytesIO()
        self.model.save(model)
        state: dict[str, Any] = {
            "model": model.getvalue(),
            "numpy": np.random.get_state(),
            "action_space": self.model.action_space.np_random.bit_generator.state,
        }
        if isinstance(self.model, DQN):
            replay = io.BytesIO()
            self.model.save_replay_buffer(replay)
            state["replay"] = replay.getvalue()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        env = self.model.get_env()
        algorithm = ALGORITHMS[self.config.run.agent]
        self.model = algorithm.load(io.BytesIO(state["model"]), env=env, device="cpu",
                                    force_reset=False)  # fmt: skip
        if "replay" in state:
            assert isinstance(self.model, DQN)
            self.model.load_replay_buffer(io.BytesIO(state["replay"]))
        # SB3's load seeds numpy's and the action space's generators again: as they were
        np.random.set_state(state["numpy"])
        self.model.action_space.np_random.bit_generator.state = state["action_space"]

    def network_states(self) -> dict[str, dict[str, Any]]:
        return {"policy": self.model.policy.state_dict()}

    def transfer_from(self, networks: dict[str, dict[str, Any]]) -> None:
        self.model.policy.load_state_dict(networks["policy"])
