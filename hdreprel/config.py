"""The training configuration: a run's, its agent's and its learners' settings, each a frozen
dataclass that checks its own fields, composed into the TrainConfig saved with every run.

- ``RunConfig``: which run it is and its cadence (domain, task, agent, seed, steps; when it
  collects, trains, evaluates and checkpoints);
- ``AgentConfig``: how the agent acts and what it learns from (exploration, t_R, the options'
  switches, the grounding network);
- ``DQNConfig``: the hyperparameters of one double-DQN learner (networks, update, replay),
  everything ``hdreprel.learning.dqn.DoubleDQN`` reads.

``TrainConfig`` holds one of each (``config.run``, ``config.agent``, ``config.learner``) and
checks only what spans two of them. To the outside a config stays flat: each flag field has a
one-line help text (its ``metadata["help"]``) that becomes a flag of ``hdreprel train``
(``--lr``), and config.json holds one key per flag; each name belongs to exactly one section,
and ``TrainConfig.of`` and ``TrainConfig.replace`` hand it there. Defaults are the paper's
where the paper gives a value (Table I) and our documented choices where it does not. This
module loads no torch: reading a config (``hdreprel plan``, ``hdreprel report``) needs none.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping
from dataclasses import Field, dataclass, field, fields
from pathlib import Path
from typing import Any

from hdreprel.config_checks import SEED_LIMIT, check_ranges, check_type, check_types
from hdreprel.declarations import (
    bundled_domains,
    domain_key,
    is_domain_path,
    load_declaration,
)
from hdreprel.errors import ConfigError
from hdreprel.files import read_text, write_atomic
from hdreprel.learning.dtypes import UPDATE_DTYPES, native_bfloat16

EVAL_SEED_BASE = 1_000_000
"""Evaluation episodes use seeds EVAL_SEED_BASE + i, never seen in training."""
SB3_AGENTS = ("sb3-dqn", "sb3-ppo")
"""Agents whose learning Stable-Baselines3 does (hdreprel.agents.sb3): its DQN and PPO."""
AGENTS = ("hdreprel", "dqn", *SB3_AGENTS)
LEGACY_DEFAULTS = {
    "ground_latents": False,
    "hindsight": 0,
    "mask_noops": False,
    "argument_marks": False,
    "update_dtype": "float32",
    "abstraction": "closure",
    "sb3": "",
    "watch_dynamics": False,
    "plan_choice": "first",
}
"""What a saved config that lacks a field was trained with (the field came later)."""
ABSTRACTIONS = ("closure", "full")
"""What an HDRePReL option's network may see (``AgentConfig.abstraction``)."""
PLAN_CHOICES = ("first", "learned")
"""Which of the planner's plans an HDRePReL executor runs (``AgentConfig.plan_choice``)."""
RECORDING_ONLY = ("watch_dynamics",)
"""Fields that change what a run records, never what it learns: two configs that differ in
them alone are the same run (a grid's committed cell, a resume)."""
NOT_PRESETS = ("domain", "task", "agent", "seed")
"""Config fields that say which run it is: no domain declaration may preset them."""
MAX_WIDTH = 65_536
"""The widest hidden layer or conv layer a config may ask for."""
MAX_LAYERS = 16
"""The most hidden layers a config may ask for."""
MAX_THREADS = 1_024
"""The most torch CPU threads a config may ask for (``train`` and ``experiment --check`` also
refuse more than the machine's CPUs: hdreprel.runs.memory.check_memory)."""


def _f(default: Any, help: str, *, none: bool = False, shown: str | None = None) -> Any:
    """A flag field: a flag of ``hdreprel train`` and a key of config.json (``none``: its
    section also takes None, which no flag can say; ``shown``: what ``--help`` says the
    default of a new run is, where that is not the field's default alone)."""
    metadata = {"help": help, "flag": True, "none": none, "shown": shown}
    return field(default=default, metadata=metadata)


def _fixed(default: Any, help: str) -> Any:
    """A field that is no flag and no key of config.json: every run keeps its default."""
    return field(default=default, metadata={"help": help, "flag": False, "none": False})


@dataclass(frozen=True)
class RunConfig:
    """Which run it is, how long it trains, and when it collects, trains, evaluates and
    checkpoints."""

    domain: str = _f(
        "taxi",
        "domain: a bundled one (a file of domains/: taxi, craftworld, ...) or the path of a "
        "domain file, its environment declared beside it (NAME.toml)",
    )
    task: str = _f(
        "1",
        "task preset: taxi 1, 2, 3 (passengers); craftworld make_bread, build_house, break_rock",
        shown="the first task the domain's .toml declares: taxi 1, craftworld make_bread",
    )
    agent: str = _f(
        "hdreprel",
        "agent: hdreprel (planner + one DQN per lifted option), dqn (one end-to-end double "
        "DQN), sb3-dqn or sb3-ppo (Stable-Baselines3's DQN or PPO on the whole observation)",
    )
    steps: int = _f(100_000, "environment steps to train for")
    seed: int = _f(0, f"seed of python, numpy, torch and the environment (0 to {SEED_LIMIT - 1:,})")
    # --- batch-mode cadence (the paper gives none) ---
    collect_steps: int = _f(100, "environment steps collected between two training phases")
    updates_per_step: float = _f(
        1.0,
        "updates per collected transition in a training phase "
        "(split among the options' learners by what each collected)",
    )
    learning_starts: int = _f(
        1_000,
        "environment steps before the first training phase; from then on each option's learner "
        "trains once its buffer holds a batch (a rare option, Craftworld's pick, would "
        "otherwise wait for its own 1000 transitions)",
    )
    # --- evaluation and bookkeeping ---
    eval_every: int = _f(5_000, "environment steps between greedy evaluations")
    eval_episodes: int = _f(20, "episodes per evaluation, on fixed evaluation seeds")
    checkpoint_every: int = _f(10_000, "environment steps between checkpoints")
    threads: int = _f(1, "torch CPU threads (one is fastest for networks this small)")
    watch_dynamics: bool = _f(
        True,
        "check each training step's change of facts against the domain file's operators and "
        "events, as hdreprel check does: what they do not explain is counted in dynamics.json "
        "and metrics.csv's unexplained column, the first also on the console",
    )

    def __post_init__(self) -> None:
        check_types(self)
        if is_domain_path(self.domain):  # recorded absolute, to be found from anywhere
            object.__setattr__(self, "domain", domain_key(self.domain))
        check_ranges(
            self,
            [
                (
                    "domain",
                    is_domain_path(self.domain) or self.domain in bundled_domains(),
                    f"one of {', '.join(bundled_domains())} or the path of a domain file",
                ),
                ("agent", self.agent in AGENTS, f"one of {', '.join(AGENTS)}"),
                ("steps", self.steps >= 1, "at least 1"),
                ("seed", 0 <= self.seed < SEED_LIMIT, f"in [0, {SEED_LIMIT - 1:,}]"),
                ("collect_steps", self.collect_steps >= 1, "at least 1"),
                ("updates_per_step", self.updates_per_step >= 0, "non-negative"),
                ("eval_every", self.eval_every >= 1, "at least 1"),
                ("eval_episodes", self.eval_episodes >= 1, "at least 1"),
                ("checkpoint_every", self.checkpoint_every >= 1, "at least 1"),
                (
                    "threads",
                    1 <= self.threads <= MAX_THREADS,
                    f"in [1, {MAX_THREADS:,}]",
                ),
            ],
        )


@dataclass(frozen=True)
class AgentConfig:
    """How an agent acts (exploration, the options' rewards and limits) and what it learns
    from (the experience switches and the grounding network)."""

    subgoal_reward: float = _f(30.0, "t_R, the intrinsic reward on reaching an option's subgoal")
    sb3: str = _f(
        "",
        "Stable-Baselines3 keywords for an sb3-* agent, KEY=VALUE[,KEY=VALUE...], e.g. "
        "'n_steps=512,ent_coef=0.01' (each a constructor keyword of SB3's DQN or PPO; over "
        "the settings mapped from this config: docs/training.md)",
    )
    mask_noops: bool = _f(
        True,
        "greedy actions only among those the environment's info['action_mask'] says change "
        "the state (no walking into walls, no pick with nothing to pick; see docs/design.md)",
    )
    mask_targets: bool = _f(
        False,
        "with mask_noops, TD targets take their maximum among the actions the next state's "
        "info['action_mask'] allows, the ones the greedy policy chooses from (Craftworld's "
        "preset; see docs/design.md)",
    )
    # --- exploration (the paper gives none) ---
    epsilon_start: float = _f(1.0, "initial exploration rate")
    epsilon_end: float = _f(
        0.1, "final exploration rate (0.05 left whole depot pairs unlearned; see docs/design.md)"
    )
    epsilon_decay_steps: int = _f(50_000, "environment steps of linear epsilon decay")
    option_step_limit: int = _f(100, "steps an option may run before the executor replans")
    plan_choice: str = _f(
        "first",
        "which of the planner's plans the executor runs: first (methods in file order) or "
        "learned (of up to 24 alternatives, the cheapest by the steps the agent's own options "
        "took; a tenth of training plans drawn at random; hdreprel.agents.plans)",
    )
    # --- ours: what each step teaches ---
    all_groundings: bool = _f(
        True,
        "also learn each lifted option from every step as its other applicable groundings "
        "would have seen it (one-step transitions; see docs/design.md)",
    )
    argument_marks: bool = _f(
        True,
        "end each option's input with a 0/1 per field its argument-free templates select, 1 "
        "where the field is the argument's (Craftworld's go_to reads every holdable type's "
        "cell: which one is X; taxi has none; observation:option_argument_marks/4, see "
        "docs/design.md)",
    )
    abstraction: str = _f(
        "closure",
        "what each option's network sees: closure (the fields, latent readings and image its "
        "D-FOCI closure selects) or full, the planner-only ablation (the taskable-RL "
        "baseline of Illanes et al. 2020): every option sees the image, the whole object "
        "vector and, with ground_latents, the whole latent reading, its argument's fields "
        "marked over the whole vector with argument_marks; the planner, options, subgoal "
        "rewards, replay, hindsight and sibling groundings stay as they are (see "
        "docs/design.md)",
    )
    hindsight: int = _f(
        4,
        "hindsight subgoals per step of an option whose domain file allows them (Craftworld's "
        "go_to: each cell the agent reached later in the run, as where its target lay; "
        "observation:option_hindsight/6, see docs/design.md); 0: off",
    )
    ground_latents: bool = _f(
        True,
        "train a grounding network on the latent facts of training steps (where the taxi or "
        "the agent is); options with the img: literal, and the baseline, get its reading of "
        "the image as input (see docs/design.md)",
    )
    grounding_every: int = _f(8, "environment steps per update of the grounding network")
    grounding_lr: float = _f(3e-3, "Adam learning rate of the grounding network")

    def __post_init__(self) -> None:
        check_types(self)
        check_ranges(
            self,
            [
                ("subgoal_reward", self.subgoal_reward >= 0, "non-negative"),
                ("epsilon_start", 0.0 <= self.epsilon_start <= 1.0, "in [0, 1]"),
                (
                    "epsilon_end",
                    0.0 <= self.epsilon_end <= self.epsilon_start,
                    "in [0, epsilon_start]",
                ),
                ("epsilon_decay_steps", self.epsilon_decay_steps >= 1, "at least 1"),
                ("option_step_limit", self.option_step_limit >= 1, "at least 1"),
                (
                    "plan_choice",
                    self.plan_choice in PLAN_CHOICES,
                    f"one of {', '.join(PLAN_CHOICES)}",
                ),
                (
                    "abstraction",
                    self.abstraction in ABSTRACTIONS,
                    f"one of {', '.join(ABSTRACTIONS)}",
                ),
                ("hindsight", self.hindsight >= 0, "at least 0"),
                ("grounding_every", self.grounding_every >= 1, "at least 1"),
                ("grounding_lr", self.grounding_lr > 0, "positive"),
            ],
        )

    @property
    def target_masks(self) -> bool:
        """Whether the learners' targets keep to the next state's action mask."""
        return self.mask_noops and self.mask_targets

    def epsilon(self, step: int) -> float:
        """The exploration rate after ``step`` environment steps (linear decay)."""
        if step >= self.epsilon_decay_steps:
            return self.epsilon_end  # exactly (1 + 1 * (0.1 - 1) is 0.09999999999999998)
        frac = step / self.epsilon_decay_steps
        return self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start)


@dataclass(frozen=True)
class DQNConfig:
    """Hyperparameters of one double-DQN learner (each lifted option's, or the baseline's): its
    networks, its update, its replay buffer.

    Target network: ``target <- target + tau * (online - target)`` every
    ``target_update_every`` updates; ``tau`` 1 is a hard copy. The default is Polyak averaging
    after every update with tau 0.01 (a lag of about 100 updates): training is in short
    batch-mode phases (tens of updates between collection phases), and a smooth target does not
    jump at an arbitrary point of a phase the way a periodic copy does; it costs one
    ``_foreach_lerp_`` per update, 1-2% of one (measured). The paper gives no rule.
    """

    lr: float = _f(
        1e-3, "Adam learning rate (the paper's 0.003 learns taxi slower here; see docs/design.md)"
    )
    gamma: float = _f(
        0.99, "discount factor (the paper's; Craftworld's preset differs: see docs/history.md)"
    )
    batch_size: int = _f(128, "minibatch size of an update")
    buffer_size: int = _f(100_000, "replay capacity, per learner")
    hidden: tuple[int, ...] = _f(
        (256, 256),
        f"hidden layer sizes of the Q-network MLP (at most {MAX_LAYERS} layers of 1 to "
        f"{MAX_WIDTH:,})",
    )
    channels: tuple[int, ...] = _f(
        (16, 32), "output channels of the two CNN layers (kernel 4, stride 1)"
    )
    huber_delta: float = _f(
        10.0,
        "Huber loss threshold: errors beyond it get linear, bounded "
        "gradients (1 starves the rare +40 subgoal rewards)",
    )
    target_tau: float = _f(0.01, "Polyak rate of the target network after each update")
    grad_clip: float | None = _f(10.0, "gradient norm clip", none=True)
    n_step: int = _f(
        3,
        "steps of the multi-step return each transition learns from (1: plain one-step double DQN)",
    )
    bound_targets: bool = _f(
        False,
        "clip the TD targets at the largest terminal reward stored while no non-terminal one "
        "exceeds 0 (no return can be larger then; see docs/design.md)",
    )
    update_dtype: str = _f(
        "auto",
        "dtype of the updates' matrix products: float32, bfloat16 (the Q-value head, the loss "
        "and Adam stay float32), or auto: bfloat16 where the CPU has AMX units, else float32; "
        "config.json records which (see docs/benchmarks.md)",
    )
    # --- fixed for every run ---
    target_update_every: int = _fixed(1, "updates between two target network steps")
    adam_eps: float = _fixed(1e-8, "Adam epsilon (torch's default)")
    kernel: int = _fixed(4, "conv kernel size, stride 1 (paper Table I)")

    def __post_init__(self) -> None:
        check_types(self)
        if self.update_dtype == "auto":  # resolved here, so that config.json says which
            object.__setattr__(self, "update_dtype", "bfloat16" if native_bfloat16() else "float32")
        check_ranges(
            self,
            [
                ("lr", self.lr > 0, "positive"),
                ("gamma", 0.0 <= self.gamma <= 1.0, "in [0, 1]"),
                ("batch_size", self.batch_size >= 1, "at least 1"),
                ("buffer_size", self.buffer_size >= self.batch_size, "at least batch_size"),
                (
                    "hidden",
                    len(self.hidden) <= MAX_LAYERS and all(_width(h) for h in self.hidden),
                    f"at most {MAX_LAYERS} layers of 1 to {MAX_WIDTH:,} units each",
                ),
                (
                    "channels",
                    len(self.channels) >= 1 and all(_width(c) for c in self.channels),
                    f"widths of 1 to {MAX_WIDTH:,}, one per conv layer",
                ),
                ("huber_delta", self.huber_delta > 0, "positive"),
                ("target_tau", 0.0 < self.target_tau <= 1.0, "in (0, 1]"),
                ("grad_clip", self.grad_clip is None or self.grad_clip > 0, "positive"),
                (
                    "update_dtype",
                    self.update_dtype in UPDATE_DTYPES,
                    f"one of {', '.join(UPDATE_DTYPES)} or auto",
                ),
                ("n_step", self.n_step >= 1, "at least 1"),
                ("target_update_every", self.target_update_every >= 1, "at least 1"),
                ("adam_eps", self.adam_eps > 0, "positive"),
                ("kernel", self.kernel >= 1, "at least 1"),
            ],
        )


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters and settings of one training run: the run's, its agent's, and those of
    each of its learners (``run``, ``agent``, ``learner``)."""

    run: RunConfig = field(default_factory=RunConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    learner: DQNConfig = field(default_factory=DQNConfig)

    @property
    def masks_actions(self) -> bool:
        """Whether the agent's actions keep to ``info["action_mask"]`` (in training, in its
        evaluations, in eval, explain and probe): ``mask_noops``, for the agents that can;
        Stable-Baselines3's learners act on every action."""
        return self.agent.mask_noops and self.run.agent not in SB3_AGENTS

    def __post_init__(self) -> None:
        for section, f in _section_fields():
            value = getattr(getattr(self, section), f.name)
            if f.metadata["flag"] and value is None:  # no flag, no JSON key can say None
                check_type(f.name, value, f.default)
            elif not f.metadata["flag"] and value != f.default:
                raise ConfigError(
                    f.name,
                    f"config {f.name}={value!r} is out of range: expected {f.default!r} "
                    "(a run's config.json does not record it)",
                )
        # A learner alone may have any number of conv layers; a run has the paper's two.
        check_ranges(
            self.learner,
            [
                (
                    "channels",
                    len(self.learner.channels) == 2,
                    "two positive widths (the paper's 2 CNN layers)",
                )
            ],
        )
        check_ranges(
            self.run,
            [
                (
                    "learning_starts",
                    self.learner.batch_size <= self.run.learning_starts <= self.learner.buffer_size,
                    "between batch_size and buffer_size",
                )
            ],
        )

    @classmethod
    def of(cls, **values: Any) -> TrainConfig:
        """The config of flat field values (``domain="craftworld", lr=3e-4``), each given to
        the section that owns it; the fields not named keep their defaults."""
        parts = _by_section(values)
        return cls(
            RunConfig(**parts["run"]), AgentConfig(**parts["agent"]), DQNConfig(**parts["learner"])
        )

    @classmethod
    def for_domain(cls, domain: str, **changes: Any) -> TrainConfig:
        """A new run's config on ``domain``: the defaults, then the domain's preset (the
        ``[train]`` table of its declaration: :func:`domain_presets`), then ``changes``; with
        no ``task`` among them, the domain's first declared task (taxi's ``1``)."""
        from hdreprel.train_flags import domain_presets  # it reads declarations, made of these

        presets = domain_presets(domain)
        task = changes.pop("task", None)
        if task is None:
            task = load_declaration(domain).default_task
        return cls.of(domain=domain, task=task, **{**presets, **changes})

    def replace(self, **changes: Any) -> TrainConfig:
        """This config with flat field ``changes`` (``lr=3e-4, steps=300``), each made in the
        section that owns it."""
        parts = _by_section(changes)
        return TrainConfig(
            dataclasses.replace(self.run, **parts["run"]),
            dataclasses.replace(self.agent, **parts["agent"]),
            dataclasses.replace(self.learner, **parts["learner"]),
        )

    def to_json(self) -> dict[str, Any]:
        """The flag fields by name, section by section: what config.json holds."""
        return {f.name: getattr(getattr(self, section), f.name) for section, f in flag_fields()}

    def differences(
        self, other: TrainConfig, ignore: Iterable[str] = ()
    ) -> dict[str, tuple[Any, Any]]:
        """The flag fields, other than those of ``ignore`` and RECORDING_ONLY, in which this
        config and ``other`` differ, each with its two values (this one's first), in
        config.json's order; empty where they are the same run (``ignore=("steps",)``: the
        same run, trained on)."""
        mine, theirs, skipped = self.to_json(), other.to_json(), {*ignore, *RECORDING_ONLY}
        return {
            name: (mine[name], theirs[name])
            for name in mine
            if name not in skipped and mine[name] != theirs[name]
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrainConfig:
        if not isinstance(data, dict):
            raise ValueError(f"a config is a JSON object of fields, not {type(data).__name__}")
        unknown = sorted(set(data) - set(flag_names()))
        if unknown:
            raise ValueError(f"unknown config fields {unknown}")
        values: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v
            for k, v in {**LEGACY_DEFAULTS, **data}.items()
        }
        return cls.of(**values)

    def save(self, path: Path) -> None:
        """Write config.json at ``path``, whole or not at all."""
        write_atomic(path, json.dumps(self.to_json(), indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        """The config saved at ``path``, checked as a new one is; errors name the file."""
        try:
            data = json.loads(read_text(path, "a run config"))
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"cannot read the run config {path}: {e}") from e
        try:
            return cls.from_json(data)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from e


SECTIONS: tuple[tuple[str, type[Any]], ...] = (
    ("run", RunConfig),
    ("agent", AgentConfig),
    ("learner", DQNConfig),
)
"""TrainConfig's sections: its field name and the class of each, in config.json's order."""


def _section_fields() -> list[tuple[str, Field[Any]]]:
    return [(section, f) for section, kind in SECTIONS for f in fields(kind)]


def flag_fields() -> list[tuple[str, Field[Any]]]:
    """Each flag field (a flag of ``hdreprel train``, a key of config.json) and the section
    that owns it, section by section."""
    return [(section, f) for section, f in _section_fields() if f.metadata["flag"]]


def flag_names() -> tuple[str, ...]:
    """The names of the flag fields: the keys of config.json."""
    return tuple(f.name for _, f in flag_fields())


def _by_section(values: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Flat flag values split by the section that owns each; a name that is no flag field
    is a TypeError, as a dataclass's unknown keyword is."""
    owners = {f.name: section for section, f in flag_fields()}
    parts: dict[str, dict[str, Any]] = {section: {} for section, _ in SECTIONS}
    for name, value in values.items():
        if name not in owners:
            raise TypeError(
                f"{name!r} is not a field of a run's config (see hdreprel train --help)"
            )
        parts[owners[name]][name] = value
    return parts


def _width(units: int) -> bool:
    """Whether a layer of ``units`` (a hidden layer's, a conv layer's channels) can be asked
    for: 1 to MAX_WIDTH."""
    return 1 <= units <= MAX_WIDTH


def transfer_config(config: TrainConfig, source: TrainConfig, given: Iterable[str]) -> TrainConfig:
    """The config of a run that starts from the networks of a run trained with ``source``
    (+T): its exploration goes on from where the source's ended (ε starts at the source's
    final value), unless ``given``, the fields the user set, names ``epsilon_start``.

    Restarting at ε = 1 on fresh buffers made a transferred taxi agent that succeeds
    zero-shot fall to 0.05 within 5K steps: the curve then measured the restart, not the
    transfer (docs/design.md#transfer-t-exploration-goes-on-from-the-sources-end).
    """
    if "epsilon_start" in given:
        return config
    start = source.agent.epsilon(source.run.steps)
    return config.replace(epsilon_start=start, epsilon_end=min(config.agent.epsilon_end, start))
