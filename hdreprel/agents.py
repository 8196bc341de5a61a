"""The two agents that the training loop runs: HDRePReL and the end-to-end DQN baseline.

Both act on the raw hybrid observation ``{"image", "objects"}`` and the facts in ``info``,
store their own transitions, and train in batch mode when the loop asks. HDRePReL keeps one
double DQN per *lifted* option (taxi: pick/1, drop/1), each with its own replay buffer, and
feeds it the option's abstract state; the executor (Prolog plans, terminations, replanning)
decides which option acts and what reward it earns (paper Def. 2). The baseline is one double
DQN on the image and the whole object vector, with the environment's reward.

Learning from every grounding (``TrainConfig.all_groundings``, ours, not the paper's): the
groundings of a lifted option share one network, so a step taken while go_to(axe) runs is
also a step of go_to(hammer), go_to(wheat), ...: the same action, each grounding's own
abstract state, and the reward that grounding would have earned (t_R where the step reaches
its beta). Each step therefore also stores a one-step transition for every other grounding
of the running lifted option that was applicable and not yet terminated before it; Q-learning
is off-policy, so they are exact experience (Sutton, Precup and Singh's intra-option
learning, applied across groundings; Kaelbling's all-goals updating). They add data, not
updates: the update budget still counts the running option's transitions alone. Where a
lifted option has one grounding at a time (taxi with one passenger), nothing changes.

Grounding the latent facts (``TrainConfig.ground_latents``, ours): both agents can also
train a grounding network (hdreprel.grounding) on the latent facts of their training steps.
Its reading of the image (where the taxi or the Craftworld agent is) joins the inputs of the
options whose closure has the ``img:`` literal, and the front of the baseline's vector;
stored transitions hold the true values, acting reads the image.

Hindsight subgoals (``TrainConfig.hindsight``, ours): where the domain file allows it, a
finished run of an option is replayed with its argument on the cells the agent reached
(hdreprel.hindsight); more data, no more updates. Greedy actions keep to the environment's
``info["action_mask"]`` when the caller passes it (``TrainConfig.mask_noops``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import torch

from hdreprel.config import TrainConfig
from hdreprel.dqn import DoubleDQN, DQNConfig, Mask, masked_argmax
from hdreprel.executor import OptionEnd, OptionExecutor, OptionStep
from hdreprel.grounding import GROUNDING, LatentGrounder
from hdreprel.hindsight import Drawn, HindsightRule, HindsightSegment, SegmentStep
from hdreprel.knowledge import Domain, Option, OptionStatus
from hdreprel.merge import AbstractionInputs
from hdreprel.replay import ReplayBuffer

Observation = dict[str, npt.NDArray[np.float32]]
Image = npt.NDArray[np.float32]
Vector = npt.NDArray[np.float32]


def q_values(dqn: DoubleDQN, images: list[Image | None], vectors: list[Vector]) -> torch.Tensor:
    """The online network's action values ``(B, actions)`` of one learner for a batch of
    inputs (one forward pass)."""
    with torch.inference_mode():
        image_batch = None if images[0] is None else torch.from_numpy(np.stack(images))  # type: ignore[arg-type]
        q: torch.Tensor = dqn.online(image_batch, torch.from_numpy(np.stack(vectors)))
    return q


def greedy_actions(
    dqn: DoubleDQN,
    images: list[Image | None],
    vectors: list[Vector],
    masks: list[Mask | None] | None = None,
) -> npt.NDArray[np.int64]:
    """The greedy actions of one learner for a batch of inputs (one forward pass), each
    among the actions its mask allows (see ``masked_argmax``)."""
    return masked_argmax(q_values(dqn, images, vectors), masks)


class Controller(Protocol):
    """Whatever drives one episode: the training agent, or a greedy copy for evaluation."""

    def reset(self, obs: Observation, info: dict[str, Any]) -> None: ...

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        """An epsilon-greedy action; the greedy one among those ``mask`` allows."""
        ...

    def policy_input(self, obs: Observation) -> tuple[DoubleDQN, Image | None, Vector]:
        """The learner that acts now and its input, so evaluation can batch many episodes."""
        ...

    def observe(
        self,
        obs: Observation,
        action: int,
        reward: float,
        next_obs: Observation,
        info: dict[str, Any],
        terminated: bool,
        truncated: bool,
    ) -> None: ...

    @property
    def gave_up(self) -> bool:
        """No plan reaches the goal from here: the episode should end."""
        ...


def dqn_config(config: TrainConfig) -> DQNConfig:
    """The learner hyperparameters of a run."""
    return DQNConfig(
        lr=config.lr,
        gamma=config.gamma,
        batch_size=config.batch_size,
        hidden=config.hidden,
        channels=config.channels,
        huber_delta=config.huber_delta,
        target_tau=config.target_tau,
        grad_clip=config.grad_clip,
        update_dtype=config.update_dtype,
    )


@dataclass
class _Learner:
    """One double DQN with its replay buffer, its n-step window, and its share of the update
    budget."""

    dqn: DoubleDQN
    buffer: ReplayBuffer
    uses_image: bool
    n_step: int = 1
    new_transitions: int = 0
    update_credit: float = 0.0
    window: list[tuple[Image | None, Vector, int, float]] = field(default_factory=list)

    def store(
        self,
        image: Image | None,
        vector: Vector,
        action: int,
        reward: float,
        next_image: Image | None,
        next_vector: Vector,
        terminal: bool,
        ends: bool,
    ) -> None:
        """Add one step of this learner's trajectory. Steps become n-step transitions (reward
        the discounted sum over up to n steps, bootstrapped by gamma**k): a full window
        yields its oldest step; a trajectory that ends (``terminal``, or cut off: ``ends``)
        yields all of them."""
        self.window.append((image, vector, action, reward))
        gamma = self.dqn.config.gamma
        if terminal or ends:
            while self.window:
                self._emit(gamma, next_image, next_vector, terminal)
        elif len(self.window) == self.n_step:
            self._emit(gamma, next_image, next_vector, False)

    def _emit(
        self, gamma: float, next_image: Image | None, next_vector: Vector, terminal: bool
    ) -> None:
        image, vector, action, _ = self.window[0]
        ret = sum(gamma**i * r for i, (_, _, _, r) in enumerate(self.window))
        self.buffer.add(
            image, vector, action, ret, next_image, next_vector, terminal, steps=len(self.window)
        )
        self.window.pop(0)
        self.new_transitions += 1

    def train(self, config: TrainConfig, rng: np.random.Generator) -> list[float]:
        self.update_credit += config.updates_per_step * self.new_transitions
        self.new_transitions = 0
        if len(self.buffer) < config.batch_size:
            return []
        n = int(self.update_credit)
        self.update_credit -= n
        bound = self.buffer.return_bound() if config.bound_targets else None
        return [
            self.dqn.update(self.buffer.sample(config.batch_size, rng), bound) for _ in range(n)
        ]

    def state_dict(self) -> dict[str, Any]:
        return {
            "dqn": self.dqn.state_dict(),
            "buffer": self.buffer.state_dict(),
            "new_transitions": self.new_transitions,
            "update_credit": self.update_credit,
            "window": list(self.window),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.dqn.load_state_dict(state["dqn"])
        self.buffer.load_state_dict(state["buffer"])
        self.new_transitions = int(state["new_transitions"])
        self.update_credit = float(state["update_credit"])
        self.window = list(state["window"])


def make_grounder(
    config: TrainConfig, domain: Domain | None, image_shape: tuple[int, int, int]
) -> LatentGrounder | None:
    """The grounding network a config asks for, or None (switched off, or a domain that
    declares no latent_field/1)."""
    if not config.ground_latents or domain is None or not domain.latent_layout().fields:
        return None
    return LatentGrounder(
        domain.latent_layout(),
        image_shape,
        lr=config.grounding_lr,
        batch_size=config.batch_size,
        capacity=config.buffer_size,
    )


@dataclass
class _Grounding:
    """An agent's grounding network during training: the true latent vector of the current
    state, the examples it collects, and its share of the training phases (one update per
    ``every`` environment steps)."""

    grounder: LatentGrounder
    every: int
    truth: Vector = field(default_factory=lambda: np.zeros(0, dtype=np.float32))
    steps: int = 0

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        classes = self.grounder.classes(info["facts"])
        self.truth = self.grounder.encode(classes[None])[0]
        self.grounder.add(obs["image"], classes)

    def read(self, obs: Observation) -> Vector:
        """The network's reading of the current state (counted against the truth)."""
        return self.grounder.read_one(obs["image"], self.truth)

    def observe(self, next_obs: Observation, info: dict[str, Any]) -> tuple[Vector, Vector]:
        """The true latent vectors before and after a step."""
        before = self.truth
        self.reset(next_obs, info)
        self.steps += 1
        return before, self.truth

    def train(self, rng: np.random.Generator) -> list[float]:
        n, self.steps = divmod(self.steps, self.every)
        losses = [self.grounder.update(rng) for _ in range(n)]
        return [x for x in losses if x is not None]

    def state_dict(self) -> dict[str, Any]:
        return {"grounder": self.grounder.state_dict(), "truth": self.truth, "steps": self.steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.grounder.load_state_dict(state["grounder"])
        self.truth = state["truth"]
        self.steps = int(state["steps"])


class HDRePReLAgent:
    """Planner + reasoner + one double DQN per lifted option (paper Fig. 3)."""

    def __init__(
        self,
        config: TrainConfig,
        domain: Domain,
        goal: str,
        slots: int,
        image_shape: tuple[int, int, int],
    ) -> None:
        self.config = config
        self.domain = domain
        self.goal = goal
        self.image_shape = image_shape
        self.grounder = make_grounder(config, domain, image_shape)
        self.grounding = (
            None if self.grounder is None else _Grounding(self.grounder, config.grounding_every)
        )
        self.inputs = AbstractionInputs(domain, slots, self.grounder, config.argument_marks)
        self.learners: dict[str, _Learner] = {}
        self.groundings: dict[str, Option] = {}  # the option each learner was first made for
        self.episode = GreedyHDRePReL(self)  # runs the training episode's plan
        self._transfer: dict[str, dict[str, Any]] = {}
        self.untrained: set[str] = set()
        """Lifted options that started without networks although others were given (a
        checkpoint from a run in which they never ran)."""
        self._pending: (
            tuple[Option, npt.NDArray[np.float32] | None, npt.NDArray[np.float32]] | None
        ) = None
        self._statuses: dict[Option, OptionStatus] = {}  # every grounding, in this state
        self.segment = HindsightSegment(config.hindsight)
        self._rules: dict[Option, HindsightRule | None] = {}
        self._facts: frozenset[str] = frozenset()  # the current state's, where hindsight runs
        # the environment's reward when a grounding really reached its subgoal in a state
        # where one of its hindsight side-effect conditions held
        self._reach_rewards: dict[tuple[Option, frozenset[str]], float] = {}

    @property
    def loss_names(self) -> tuple[str, ...]:
        names = tuple(o.split("/")[0] for o in self.domain.options)
        return names if self.grounder is None else (*names, GROUNDING)

    def new_executor(self) -> OptionExecutor:
        return OptionExecutor(
            self.domain, self.goal, self.config.subgoal_reward, self.config.option_step_limit
        )

    def learner(self, option: Option) -> _Learner:
        """The learner of ``option``'s lifted option, made on first use (its input shape
        comes from the closure and the observation declaration)."""
        lifted = option.lifted
        if lifted not in self.learners:
            spec = self.inputs.spec(option)
            image = self.image_shape if spec.uses_image else None
            dqn = DoubleDQN(dqn_config(self.config), image, spec.vector_dim)
            if lifted in self._transfer:
                dqn.load_networks_from(self._transfer[lifted])
            elif self._transfer:
                self.untrained.add(lifted)
            buffer = ReplayBuffer(self.config.buffer_size, image, spec.vector_dim)
            self.learners[lifted] = _Learner(dqn, buffer, spec.uses_image, self.config.n_step)
            self.groundings[lifted] = option
        return self.learners[lifted]

    def abstract_state(
        self, option: Option, obs: Observation, latent: Vector | None = None
    ) -> tuple[npt.NDArray[np.float32] | None, npt.NDArray[np.float32]]:
        """``option``'s view of an observation: the image if its closure has latent
        literals, and the vector: its entries of the latent vector ``latent`` (with a
        grounding network; None: read it off the image), then the structured entries its
        closure selects."""
        learner = self.learner(option)
        image = obs["image"] if learner.uses_image else None
        if self.grounder is not None and latent is None:
            latent = self.grounder.read_one(obs["image"])
        return image, self.inputs.select(option, obs["objects"], latent)

    # --- the training episode ------------------------------------------------------------

    @property
    def executor(self) -> OptionExecutor:
        """The executor of the training episode."""
        return self.episode.executor

    @property
    def replans(self) -> int | None:
        return self.executor.replans

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        self.episode.reset(obs, info)
        if self.grounding is not None:
            self.grounding.reset(obs, info)
        if self.config.all_groundings:
            self._statuses = self.domain.groundings(info["facts"])
        if self.config.hindsight:
            self._facts = frozenset(info["facts"])

    @property
    def gave_up(self) -> bool:
        return self.episode.gave_up

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        read = None if self.grounding is None else self.grounding.read(obs)
        dqn, image, vector = self.input_with(self.executor, obs, read)
        option = self.executor.current
        assert option is not None
        stored = vector  # the transition observe() completes holds the true latent values
        if self.grounding is not None:
            stored = self.inputs.select(option, obs["objects"], self.grounding.truth)
        self._pending = (option, image, stored)
        return dqn.act(image, vector, epsilon, rng, mask)

    def policy_input(self, obs: Observation) -> tuple[DoubleDQN, Image | None, Vector]:
        return self.episode.policy_input(obs)

    def input_with(
        self, executor: OptionExecutor, obs: Observation, latent: Vector | None = None
    ) -> tuple[DoubleDQN, Image | None, Vector]:
        """The learner of ``executor``'s running option and that option's view of ``obs``
        (``latent``: see ``abstract_state``)."""
        option = executor.current
        if option is None:
            raise RuntimeError("no option is running: the episode should have ended")
        image, vector = self.abstract_state(option, obs, latent)
        return self.learner(option).dqn, image, vector

    def observe(
        self,
        obs: Observation,
        action: int,
        reward: float,
        next_obs: Observation,
        info: dict[str, Any],
        terminated: bool,
        truncated: bool,
    ) -> None:
        assert self._pending is not None, "observe() follows act()"
        option, image, vector = self._pending
        self._pending = None
        before = after = None
        if self.grounding is not None:
            before, after = self.grounding.observe(next_obs, info)
        others: list[Option] = []
        statuses: dict[Option, OptionStatus] | None = None
        if self.config.all_groundings:
            # one Prolog call gives the running option's status and its siblings'
            others = self._other_groundings(option)
            statuses = self.domain.groundings(info["facts"], [option, *others])
        step: OptionStep = self.executor.step(
            info["facts"],
            reward,
            terminated,
            truncated,
            None if statuses is None else statuses[option],
        )
        next_image, next_vector = self.abstract_state(option, next_obs, after)
        ends = step.end is not OptionEnd.RUNNING or self.executor.current is None
        self.learner(option).store(
            image, vector, action, step.reward, next_image, next_vector, step.terminal, ends
        )
        if self.config.hindsight:
            rule = self.hindsight_rule(option)
            if rule is not None:
                if step.end is OptionEnd.SUBGOAL:  # what reaching it pays, by condition
                    for condition in rule.conditions(self._facts):
                        self._reach_rewards[(option, condition)] = reward
                if not terminated:
                    cells = self.domain.latent_layout().encode  # the agent's, before and after
                    self.segment.add(
                        SegmentStep(
                            obs["objects"],
                            next_obs["objects"],
                            image,
                            next_image,
                            before,
                            after,
                            action,
                            reward,
                            cells(self._facts)[rule.cell],
                            cells(info["facts"])[rule.cell],
                            self._hindsight_targets(
                                option, others, rule, obs, next_obs, info["facts"]
                            ),
                        )
                    )
                if ends:
                    self._store_hindsight(option)
            self._facts = frozenset(info["facts"])
        if statuses is not None:
            self._store_other_groundings(
                option,
                others,
                (obs, before),
                action,
                reward,
                (next_obs, after),
                statuses,
                terminated,
            )
            self._statuses = statuses

    def _other_groundings(self, option: Option) -> list[Option]:
        """The other groundings of ``option``'s lifted option that could have been running in
        this state: applicable and not terminated."""
        return [
            other
            for other, status in self._statuses.items()
            if other != option
            and other.lifted == option.lifted
            and status.applicable
            and not status.terminated
        ]

    def _store_other_groundings(
        self,
        option: Option,
        others: list[Option],
        state: tuple[Observation, Vector | None],
        action: int,
        reward: float,
        next_state: tuple[Observation, Vector | None],
        after: dict[Option, OptionStatus],
        terminated: bool,
    ) -> None:
        """The step as experience of each of ``others`` (each state: the observation and its
        true latent vector). Its reward is R_o of that grounding (t_R + R if the step reaches
        its beta); its transition is terminal at its subgoal, where its operator stops
        applying (it failed), or at the task's end."""
        buffer = self.learner(option).buffer
        for other in others:
            now = after[other]
            r = reward + self.config.subgoal_reward if now.terminated else reward
            done = now.terminated or not now.applicable or terminated
            image, vector = self.abstract_state(other, *state)
            next_image, next_vector = self.abstract_state(other, *next_state)
            buffer.add(image, vector, action, r, next_image, next_vector, done)

    def hindsight_rule(self, option: Option) -> HindsightRule | None:
        """Where ``option``'s subgoal can be relabelled in hindsight (hdreprel.hindsight),
        or None."""
        if option not in self._rules:
            found = self.domain.hindsight(option, self.inputs.slots)
            rule = None
            if found is not None:
                cell = self.domain.latent_layout().fields[found.latent]
                layout = self.domain.layout(self.inputs.slots)
                target = layout.fields[found.fields[0]]
                drawn = None
                if found.drawn:  # every object instance's cell, to keep obstacles alone
                    occupants = [
                        (f.offset, f.offset + 1)
                        for f in layout.fields
                        if f.codec == "cell" and f.scale == target.scale
                    ]
                    drawn = Drawn(target.scale, np.asarray(occupants, dtype=np.int64))
                rule = HindsightRule(
                    slice(cell.offset, cell.offset + cell.width),
                    slice(target.offset, target.offset + target.width),
                    found.unless,
                    found.only,
                    drawn,
                )
            self._rules[option] = rule
        return self._rules[option]

    def _hindsight_targets(
        self,
        option: Option,
        others: list[Option],
        rule: HindsightRule,
        obs: Observation,
        next_obs: Observation,
        next_facts: frozenset[str],
    ) -> tuple[tuple[tuple[str, tuple[str, ...]], slice, float | None, Drawn | None], ...]:
        """The groundings (``option`` and ``others``) that a step may be replayed for: each
        has a hindsight rule that reads the agent's cell where ``rule`` does and admits the
        states before and after the step (where its argument would steer the agent, the facts
        that stop it hold: the step is one of a run the option could go on with), its
        argument did not change in the step, and where one of its side-effect conditions
        holds, the reward of reaching its subgoal under it has been seen (``_reach_rewards``)."""
        targets = []
        for grounding in (option, *others):
            r = self.hindsight_rule(grounding)
            if (
                r is None
                or r.cell != rule.cell
                or not (r.admits(self._facts) and r.admits(next_facts))
                or not np.array_equal(obs["objects"][r.target], next_obs["objects"][r.target])
            ):
                continue
            conditions = r.conditions(self._facts)
            reach: float | None = None
            if conditions:
                seen = [self._reach_rewards.get((grounding, c)) for c in conditions]
                if len(seen) != 1 or seen[0] is None:
                    continue
                reach = seen[0]
            targets.append(((grounding.name, grounding.args), r.target, reach, r.drawn))
        return tuple(targets)

    def _store_hindsight(self, option: Option) -> None:
        """The finished run of ``option`` as experience of its groundings with their argument
        where the agent went (one-step transitions: data, not updates)."""
        buffer = self.learner(option).buffer
        for r in self.segment.relabel(self.config.subgoal_reward):
            step, grounding = r.step, Option(*r.grounding)
            vector = self.inputs.select(grounding, r.objects, step.latent)
            next_vector = self.inputs.select(grounding, r.next_objects, step.next_latent)
            image = step.image if r.image is None else r.image
            next_image = step.next_image if r.next_image is None else r.next_image
            buffer.add(image, vector, step.action, r.reward, next_image, next_vector, r.done)

    # --- learning ----------------------------------------------------------------------------

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        """A training phase: each option's learner does its share of the updates, then the
        grounding network its own."""
        losses = {
            lifted.split("/")[0]: learner.train(self.config, rng)
            for lifted, learner in sorted(self.learners.items())
        }
        if self.grounding is not None:
            losses[GROUNDING] = self.grounding.train(rng)
        return losses

    def greedy(self) -> GreedyHDRePReL:
        return GreedyHDRePReL(self)

    def state_dict(self) -> dict[str, Any]:
        executor = self.executor
        return {
            "learners": {k: v.state_dict() for k, v in self.learners.items()},
            "statuses": [(o.name, o.args, tuple(st)) for o, st in self._statuses.items()],
            "groundings": {k: (o.name, o.args) for k, o in self.groundings.items()},
            "executor": {
                "plan": [(o.name, o.args) for o in executor.plan],
                "index": executor.index,
                "option_steps": executor.option_steps,
                "replans": executor.replans,
                "stuck": executor.stuck,
            },
            "grounding": None if self.grounding is None else self.grounding.state_dict(),
            "hindsight": self.segment.state_dict(),
            "facts": sorted(self._facts),
            "reach_rewards": [
                (o.name, o.args, sorted(c), r) for (o, c), r in self._reach_rewards.items()
            ],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore the learners, the grounding network and the executor of a checkpoint."""
        if self.grounding is not None:
            self.grounding.load_state_dict(state["grounding"])
        for lifted, learner_state in state["learners"].items():
            name, args = state["groundings"][lifted]
            self.learner(Option(name, tuple(args))).load_state_dict(learner_state)
        self._statuses = {  # absent from checkpoints of runs before all_groundings existed
            Option(name, tuple(args)): OptionStatus(*st)
            for name, args, st in state.get("statuses", [])
        }
        if "hindsight" in state:  # absent from checkpoints of runs before hindsight existed
            self.segment.load_state_dict(state["hindsight"])
            self._facts = frozenset(state["facts"])
            self._reach_rewards = {
                (Option(name, tuple(args)), frozenset(c)): r
                for name, args, c, r in state["reach_rewards"]
            }
        e = state["executor"]
        self.executor.plan = [Option(n, tuple(a)) for n, a in e["plan"]]
        self.executor.index = e["index"]
        self.executor.option_steps = e["option_steps"]
        self.executor.replans = e["replans"]
        self.executor.stuck = e["stuck"]

    def network_states(self) -> dict[str, dict[str, Any]]:
        """The networks alone, by lifted option (and the grounding network): what a transfer
        (+T) takes along."""
        networks = {k: v.dqn.network_state() for k, v in self.learners.items()}
        return _with_grounder(networks, self.grounder)

    def transfer_from(self, networks: dict[str, dict[str, Any]]) -> None:
        """Start each lifted option's network from ``networks`` (fresh buffers)."""
        self._transfer = _load_grounder(dict(networks), self.grounder)
        for lifted, learner in self.learners.items():
            if lifted in self._transfer:
                learner.dqn.load_networks_from(self._transfer[lifted])


class _GreedyPolicy:
    """A policy that acts as ``policy_input`` says: that learner, on that input."""

    def policy_input(self, obs: Observation) -> tuple[DoubleDQN, Image | None, Vector]:
        raise NotImplementedError

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        dqn, image, vector = self.policy_input(obs)
        return dqn.act(image, vector, epsilon, rng, mask)


class GreedyHDRePReL(_GreedyPolicy):
    """The HDRePReL policy for evaluation: shares the networks, has its own executor."""

    def __init__(self, agent: HDRePReLAgent) -> None:
        self.agent = agent
        self.executor = agent.new_executor()

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        self.executor.reset(info["facts"])

    @property
    def gave_up(self) -> bool:
        return self.executor.current is None

    def policy_input(self, obs: Observation) -> tuple[DoubleDQN, Image | None, Vector]:
        return self.agent.input_with(self.executor, obs)

    def observe(
        self,
        obs: Observation,
        action: int,
        reward: float,
        next_obs: Observation,
        info: dict[str, Any],
        terminated: bool,
        truncated: bool,
    ) -> None:
        self.executor.step(info["facts"], reward, terminated, truncated)


class GreedyDQN(_GreedyPolicy):
    """The baseline's policy for evaluation: acts with the network, stores nothing."""

    gave_up = False

    def __init__(self, dqn: DoubleDQN, grounder: LatentGrounder | None = None) -> None:
        self.dqn = dqn
        self.grounder = grounder

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        pass

    def policy_input(self, obs: Observation) -> tuple[DoubleDQN, Image | None, Vector]:
        if self.grounder is None:
            return self.dqn, obs["image"], obs["objects"]
        return self.dqn, obs["image"], _joined(self.grounder.read_one(obs["image"]), obs)

    def observe(
        self,
        obs: Observation,
        action: int,
        reward: float,
        next_obs: Observation,
        info: dict[str, Any],
        terminated: bool,
        truncated: bool,
    ) -> None:
        pass


class DQNAgent(GreedyDQN):
    """The paper's baseline: one double DQN on the CNN embedding of the image joined with
    the whole object vector, the same network sizes, the environment's reward. It acts as
    its greedy policy does (with epsilon) and also stores what it sees. With a grounding
    network, the vector starts with the whole latent vector (true values when stored, the
    network's reading when acting)."""

    replans = None  # no planner

    def __init__(
        self,
        config: TrainConfig,
        image_shape: tuple[int, int, int],
        vector_dim: int,
        grounder: LatentGrounder | None = None,
    ) -> None:
        self.config = config
        dim = vector_dim + (0 if grounder is None else grounder.dim)
        dqn = DoubleDQN(dqn_config(config), image_shape, dim)
        super().__init__(dqn, grounder)
        self.grounding = None if grounder is None else _Grounding(grounder, config.grounding_every)
        self.learner = _Learner(
            dqn, ReplayBuffer(config.buffer_size, image_shape, dim), True, config.n_step
        )

    @property
    def loss_names(self) -> tuple[str, ...]:
        return ("q",) if self.grounding is None else ("q", GROUNDING)

    def reset(self, obs: Observation, info: dict[str, Any]) -> None:
        if self.grounding is not None:
            self.grounding.reset(obs, info)

    def act(
        self,
        obs: Observation,
        epsilon: float,
        rng: np.random.Generator,
        mask: Mask | None = None,
    ) -> int:
        if self.grounding is None:
            return super().act(obs, epsilon, rng, mask)
        vector = _joined(self.grounding.read(obs), obs)
        return self.dqn.act(obs["image"], vector, epsilon, rng, mask)

    def observe(
        self,
        obs: Observation,
        action: int,
        reward: float,
        next_obs: Observation,
        info: dict[str, Any],
        terminated: bool,
        truncated: bool,
    ) -> None:
        vector, next_vector = obs["objects"], next_obs["objects"]
        if self.grounding is not None:
            before, after = self.grounding.observe(next_obs, info)
            vector, next_vector = _joined(before, obs), _joined(after, next_obs)
        self.learner.store(
            obs["image"],
            vector,
            action,
            reward,
            next_obs["image"],
            next_vector,
            terminated,
            terminated or truncated,
        )

    def train(self, rng: np.random.Generator) -> dict[str, list[float]]:
        losses = {"q": self.learner.train(self.config, rng)}
        if self.grounding is not None:
            losses[GROUNDING] = self.grounding.train(rng)
        return losses

    def greedy(self) -> GreedyDQN:
        return GreedyDQN(self.learner.dqn, self.grounder)

    def state_dict(self) -> dict[str, Any]:
        return {
            "learners": {"q": self.learner.state_dict()},
            "grounding": None if self.grounding is None else self.grounding.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learners"]["q"])
        if self.grounding is not None:
            self.grounding.load_state_dict(state["grounding"])

    def network_states(self) -> dict[str, dict[str, Any]]:
        return _with_grounder({"q": self.learner.dqn.network_state()}, self.grounder)

    def transfer_from(self, networks: dict[str, dict[str, Any]]) -> None:
        rest = _load_grounder(dict(networks), self.grounder)
        self.learner.dqn.load_networks_from(rest["q"])


def _joined(latent: Vector, obs: Observation) -> Vector:
    """The baseline's vector with a grounding network: the latent vector, then the objects."""
    return np.concatenate((latent, obs["objects"]))


def _with_grounder(
    networks: dict[str, dict[str, Any]], grounder: LatentGrounder | None
) -> dict[str, dict[str, Any]]:
    if grounder is not None:
        networks[GROUNDING] = grounder.network_state()
    return networks


def _load_grounder(
    networks: dict[str, dict[str, Any]], grounder: LatentGrounder | None
) -> dict[str, dict[str, Any]]:
    """Load the grounding network of ``networks`` (if both sides have one) into
    ``grounder``; the other networks."""
    state = networks.pop(GROUNDING, None)
    if grounder is not None and state is not None:
        grounder.load_network(state)
    return networks
