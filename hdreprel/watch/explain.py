"""Watching a trained agent: one greedy episode traced step by step, as the agent decided it.

Each step of the trace holds the environment's ``ansi`` picture of the state the decision was
made in, its facts, the plan with the running option, that option's abstract input decoded
back into the literals it stands for (``at(p1,r)``, ``in_taxi(p1)=0``), the grounding
network's reading of each latent fact beside the true one, the acting network's score of
every action (a DQN's Q-values, PPO's logits) with the action mask and the action chosen, the
reward, how the step ended the option, and the reason of a replan. The baselines have no
plan: their steps hold their scores (and our DQN's, its grounding reading). A trace prints
as text (``format_trace``), writes and reads back as JSON lines (``Trace.to_json_lines``,
``Trace.from_json_lines``: a header object, one object per step, a footer object), and can be
drawn as a GIF (``episode_frames``, then hdreprel.watch.gif).

The episode is the one ``hdreprel eval`` would run on that seed: the agent's greedy policy
stepped by the same ``GreedyEpisode`` (hdreprel.runs.evaluate), with the same mask rule (the
run's ``mask_noops``); the agent reads its own input back (``Controller.read_input``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from hdreprel.agents import Agent, Controller
from hdreprel.agents.executor import OptionStep
from hdreprel.agents.readback import InputLiteral, LatentReading
from hdreprel.config import TrainConfig
from hdreprel.declarations import Resize, load_declaration
from hdreprel.envs.dynamics import DynamicsMonitor
from hdreprel.envs.presets import action_names
from hdreprel.knowledge import load_domain
from hdreprel.learning.dqn import masked_argmax
from hdreprel.runs.build import make_env
from hdreprel.runs.evaluate import GreedyEpisode
from hdreprel.runs.folder import RunFolder
from hdreprel.runs.resume import load_run
from hdreprel.text import counted
from hdreprel.watch.gif import check_writable, frame_captions, write_gif

__all__ = [  # the GIF's parts live in hdreprel.watch.gif; ``hdreprel explain`` finds them here
    "InputLiteral",
    "LatentReading",
    "Trace",
    "TraceFooter",
    "TraceHeader",
    "TraceStep",
    "WatchedRun",
    "check_writable",
    "episode_frames",
    "format_footer",
    "format_header",
    "format_step",
    "format_trace",
    "frame_captions",
    "open_run",
    "trace_episode",
    "write_gif",
]

# --- the trace -------------------------------------------------------------------------------


@dataclass(frozen=True)
class TraceStep:
    """One decision and its outcome."""

    step: int
    render: str
    facts: tuple[str, ...]
    """the facts of the state the decision was made in, sorted"""
    plan: tuple[str, ...]
    running: int | None
    """the running option's index in ``plan`` (None: the baseline)"""
    inputs: tuple[InputLiteral, ...]
    latent: tuple[LatentReading, ...]
    scores: tuple[float, ...]
    """the acting network's score of each action (``TraceHeader.scores`` says what they are)"""
    mask: tuple[int, ...] | None
    action: int
    reward: float
    option_end: str | None
    """how the step ended the running option (``running``, ``subgoal``, ...)"""
    replan: str | None
    """why the executor replanned after this step"""
    new_plan: tuple[str, ...] | None
    unexplained: str | None = None
    """what the step did that the domain file's operators and events do not explain, in
    ``hdreprel check``'s words (None: nothing; hdreprel.envs.dynamics)"""

    @property
    def option(self) -> str | None:
        return None if self.running is None else self.plan[self.running]


@dataclass(frozen=True)
class TraceHeader:
    """What was traced: the run, its networks, the episode's seed and environment."""

    run: str
    domain: str
    task: str
    agent: str
    checkpoint: str
    checkpoint_step: int
    seed: int
    size: dict[str, int]
    """The size parameter the episode changed and its value (``{"passengers": 3}``); empty
    where it ran the run's own task."""
    mask_noops: bool
    actions: tuple[str, ...]
    """the name of each action: the declaration's ``env.actions``, else the default names
    (hdreprel.envs.action_names)"""
    scores: str | None
    """what the steps' scores are: ``Q-values`` (a DQN) or ``logits`` (PPO's policy); None
    where the episode took no step"""


@dataclass(frozen=True)
class TraceFooter:
    """How the episode ended."""

    steps: int
    episode_return: float
    end: str
    """``done`` (the task), ``truncated``, ``gave_up`` (no plan), ``cut`` (``--steps``)"""
    replans: int | None
    render: str
    facts: tuple[str, ...]
    unrun: tuple[str, ...] = ()
    """the options of the plan that never ran: those after the running one where the task
    ended (an environment that did more than its domain file predicts ends early)"""


@dataclass(frozen=True)
class Trace:
    """A traced episode."""

    header: TraceHeader
    steps: tuple[TraceStep, ...]
    footer: TraceFooter

    @property
    def options(self) -> list[str]:
        """The options that ran, in order, once per run (an option replanned into again
        counts again)."""
        ran: list[str] = []
        ended = True
        for s in self.steps:
            if s.option is not None and (ended or s.option != ran[-1]):
                ran.append(s.option)
            ended = s.option_end not in (None, "running")
        return ran

    def to_json_lines(self) -> list[str]:
        """The trace as JSON lines: the header, each step, the footer (``kind`` says which)."""
        return [
            json.dumps({"kind": "header", **_to_json(self.header)}),
            *(json.dumps({"kind": "step", **_to_json(s)}) for s in self.steps),
            json.dumps({"kind": "footer", **_to_json(self.footer)}),
        ]

    @classmethod
    def from_json_lines(cls, lines: Iterable[str]) -> Trace:
        """The trace that ``to_json_lines`` wrote."""
        objects = [json.loads(line) for line in lines if line.strip()]
        kinds = [o.pop("kind") for o in objects]
        if len(kinds) < 2 or kinds[0] != "header" or kinds[-1] != "footer":
            raise ValueError("a trace is a header line, step lines and a footer line")
        steps = []
        for o in objects[1:-1]:
            o["inputs"] = tuple(InputLiteral(**i) for i in o["inputs"])
            o["latent"] = tuple(LatentReading(**r) for r in o["latent"])
            steps.append(TraceStep(**_tuples(o)))
        return cls(
            TraceHeader(**_tuples(objects[0])), tuple(steps), TraceFooter(**_tuples(objects[-1]))
        )


def _to_json(value: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in value.__dataclass_fields__:
        v = getattr(value, name)
        if isinstance(v, tuple) and v and hasattr(v[0], "__dataclass_fields__"):
            v = [_to_json(x) for x in v]
        elif isinstance(v, tuple):
            v = list(v)
        out[name] = v
    return out


def _tuples(obj: dict[str, Any]) -> dict[str, Any]:
    """JSON lists back into the tuples the dataclasses hold."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in obj.items()}


# --- opening a run ---------------------------------------------------------------------------


@dataclass
class WatchedRun:
    """A run's networks loaded to be watched, and the environment they are watched in (its
    ``ansi`` render)."""

    run: Path
    checkpoint: str
    config: TrainConfig
    agent: Agent
    checkpoint_step: int
    env: gymnasium.Env[Any, Any]
    size: dict[str, int]
    """The size parameter changed and its value (``{"passengers": 3}``), or empty."""


def open_run(run: Path, checkpoint: str = "latest", resize: Resize | None = None) -> WatchedRun:
    """Load ``run``'s networks of ``checkpoint`` with an environment of the run's task, or
    with another number of objects (``resize``). Raises CheckpointError for a folder that is
    not a run or a missing checkpoint, ValueError for a size the agent cannot take."""
    config = RunFolder(run).config()
    size: dict[str, int] = {}
    if resize is not None:
        declaration = load_declaration(config.run.domain)
        arguments = declaration.resized(resize)  # refuses a flag the domain has no size for
        size = {k: v for k, v in arguments.items() if k != "max_episode_steps"}
        whole = config.run.agent != "hdreprel" or config.agent.abstraction == "full"
        if whole:  # its networks read the whole vector, of the size they were trained on
            trained = _vector_size(make_env(config))
            asked = _vector_size(make_env(config, **size))
            if asked != trained:
                raise ValueError(
                    f"{resize.flag} {resize.count}: the {config.run.agent} agent of {run} reads "
                    f"a vector of {trained} entries, and {resize.count} {declaration.size} make "
                    f"{asked} (only HDRePReL's closure inputs extend to more objects)"
                )
    config, agent, envs, step = load_run(run, 1, checkpoint, resize, render_mode="ansi")
    return WatchedRun(run, checkpoint, config, agent, step, envs[0], size)


def _vector_size(env: gymnasium.Env[Any, Any]) -> int:
    space = env.observation_space
    assert isinstance(space, gymnasium.spaces.Dict)
    shape = space["objects"].shape
    assert shape is not None
    env.close()
    return int(shape[0])


# --- tracing an episode ------------------------------------------------------------------------


def trace_episode(watched: WatchedRun, seed: int, max_steps: int | None = None) -> Trace:
    """Run one greedy episode of ``watched`` from reset seed ``seed`` (at most ``max_steps``
    steps) and trace every decision."""
    env, config = watched.env, watched.config
    episode = GreedyEpisode.start(env, watched.agent.greedy(), seed, config.masks_actions)
    controller = episode.controller
    names = action_names(load_declaration(config.run.domain), env)
    monitor = DynamicsMonitor(watched.agent.domain or load_domain(config.run.domain))
    steps: list[TraceStep] = []
    scores = None
    end = "cut"
    while max_steps is None or len(steps) < max_steps:
        if controller.gave_up:
            end = "gave_up"
            break
        facts = frozenset(episode.info["facts"])
        network, image, vector = controller.policy_input(episode.obs)
        scores = network.score_name
        q = network.action_scores([image], [vector])
        mask = episode.mask
        action = int(masked_argmax(q, [mask])[0])
        inputs, latent = controller.read_input(vector, facts)
        plan, running = tuple(map(str, controller.plan)), controller.running
        render = str(env.render())
        step, outcome = episode.step(action)
        option = None if outcome is None else outcome.option
        surprise = monitor.observe(facts, frozenset(episode.info["facts"]), action, seed,
                                   len(steps) + 1, option)  # fmt: skip
        steps.append(
            TraceStep(
                len(steps),
                render,
                tuple(sorted(facts)),
                plan,
                running,
                inputs,
                latent,
                tuple(float(x) for x in q[0].tolist()),
                None if mask is None else tuple(int(m) for m in mask),
                action,
                step.reward,
                *_option_end(controller, outcome),
                None if surprise is None else surprise.message(names),
            )
        )
        if step.terminated or step.truncated:
            end = "done" if step.terminated else "truncated"
            break
    unrun: tuple[str, ...] = ()
    if end == "done" and running is not None:
        unrun = plan[running + 1 :]
    footer = TraceFooter(
        len(steps),
        episode.episode_return,
        end,
        controller.replans,
        str(env.render()),
        tuple(sorted(episode.info["facts"])),
        unrun,
    )
    header = TraceHeader(
        str(watched.run),
        config.run.domain,
        config.run.task,
        config.run.agent,
        watched.checkpoint,
        watched.checkpoint_step,
        seed,
        watched.size,
        config.masks_actions,
        names,
        scores,
    )
    return Trace(header, tuple(steps), footer)


def _option_end(
    controller: Controller, outcome: OptionStep | None
) -> tuple[str | None, str | None, tuple[str, ...] | None]:
    """How a step ended the running option, why the plan was repaired after it, and the
    repaired plan (all None for an agent that runs no options)."""
    if outcome is None:
        return None, None, None
    new_plan = None if outcome.replan is None else tuple(map(str, controller.plan))
    return outcome.end.value, outcome.replan, new_plan


# --- text --------------------------------------------------------------------------------------


def format_header(header: TraceHeader) -> str:
    extra = "".join(f", {count} {parameter}" for parameter, count in header.size.items())
    return (
        f"{header.agent} on {header.domain} task {header.task}{extra}: {header.checkpoint} "
        f"networks (step {header.checkpoint_step}), greedy episode of seed {header.seed}"
        f"{', masked actions' if header.mask_noops else ''}"
        + ("" if header.scores is None else f"\n{header.scores}: [chosen], (masked out)")
    )


def format_step(step: TraceStep, header: TraceHeader) -> str:
    """One step of a trace as text."""
    lines = [f"--- step {step.step} " + "-" * 40, step.render.rstrip("\n")]
    if step.plan:
        marked = [f"[{o}]" if i == step.running else o for i, o in enumerate(step.plan)]
        lines.append("plan: " + " ; ".join(marked))
        lines.extend(_input_lines(step))
    lines.extend(f"latent {r}" for r in step.latent)
    q = []
    for a, value in enumerate(step.scores):
        text = f"{header.actions[a]} {value:.2f}"
        if a == step.action:
            text = f"[{text}]"
        elif step.mask is not None and any(step.mask) and not step.mask[a]:
            text = f"({text})"
        q.append(text)
    lines.append(f"{header.scores}: " + "  ".join(q))
    outcome = f"action {header.actions[step.action]}, reward {step.reward:+.2f}"
    if step.option_end is not None:
        outcome += f"; {step.option}: {step.option_end}"
    lines.append(outcome)
    if step.replan is not None:
        plan = " ; ".join(step.new_plan or ()) or "none (the agent gives up)"
        lines.append(f"REPLAN: {step.replan}; new plan: {plan}")
    if step.unexplained is not None:
        lines.append(f"UNEXPLAINED by the domain file: {step.unexplained}")
    return "\n".join(lines)


def _input_lines(step: TraceStep) -> list[str]:
    """The running option's input: the literals of its argument's fields (role first), then,
    after ``and:``, those of the other fields that hold and how many do not. An option with no
    argument (or no field of its own) has the second part alone, on the first line."""
    own = [str(i) for i in step.inputs if i.role]
    rest = [str(i) for i in step.inputs if not i.role and i.holds]
    absent = sum(1 for i in step.inputs if not i.role and not i.holds)
    others = rest + ([f"({absent} absent)"] if absent else [])
    head = f"input of {step.option}: "
    if not step.inputs:
        return [head + "(no structured input)"]
    if not own:
        return [head + "  ".join(others)]
    return [head + "  ".join(own)] + (["  and: " + "  ".join(others)] if rest else [])


def format_footer(footer: TraceFooter) -> str:
    ends = {
        "done": "the task is done",
        "truncated": "the episode was truncated",
        "gave_up": "no plan reaches the goal from here",
        "cut": "cut off by --steps",
    }
    replans = "" if footer.replans is None else f", {footer.replans} replans"
    unrun = ""
    if footer.unrun:
        unrun = (
            f"\nthe task ended with {counted(len(footer.unrun), 'planned option')} never run: "
            f"{' ; '.join(footer.unrun)} (the environment did more than the domain file's "
            "operators say: see the UNEXPLAINED steps, or hdreprel check)"
        )
    return (
        "--- end " + "-" * 42 + "\n" + footer.render.rstrip("\n") + "\n"
        f"{ends[footer.end]} after {counted(footer.steps, 'step')}: return "
        f"{footer.episode_return:.2f}"
        f"{replans}{unrun}"
    )


def format_trace(trace: Trace) -> str:
    """The whole trace as text."""
    parts = [format_header(trace.header)]
    parts.extend(format_step(s, trace.header) for s in trace.steps)
    parts.append(format_footer(trace.footer))
    return "\n".join(parts) + "\n"


# --- the animation's frames (hdreprel.watch.gif draws them) ------------------------------------


def episode_frames(watched: WatchedRun, trace: Trace) -> list[npt.NDArray[np.uint8]]:
    """The ``rgb_array`` pictures of a traced episode: after the reset, then after each step
    (the episode replayed from its seed and actions; the environments are deterministic)."""
    spec = watched.env.spec
    assert spec is not None
    env = gymnasium.make(spec, render_mode="rgb_array")
    _, info = env.reset(seed=trace.header.seed)
    frames = [np.asarray(env.render(), dtype=np.uint8)]
    for s in trace.steps:
        if tuple(sorted(info["facts"])) != s.facts:
            raise RuntimeError(f"the replay of the episode left the trace at step {s.step}")
        _, _, _, _, info = env.step(s.action)
        frames.append(np.asarray(env.render(), dtype=np.uint8))
    env.close()
    return frames
