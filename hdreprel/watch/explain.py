"""Watching a trained agent: one greedy episode traced step by step, as the agent decided it.

Each step of the trace holds the environment's ``ansi`` picture of the state the decision was
made in, its facts, the plan with the running option, that option's abstract input decoded
back into the literals it stands for (``at(p1,r)``, ``in_taxi(p1)=0``), the grounding
network's reading of each latent fact beside the true one, the Q-value of every action with
the action mask and the action chosen, the reward, how the step ended the option, and the
reason of a replan. The baseline has no plan: its steps hold its Q-values and its grounding
reading. A trace prints as text (``format_trace``), writes and reads back as JSON lines
(``Trace.to_json_lines``, ``Trace.from_json_lines``: a header object, one object per step, a
footer object), and can be drawn as a GIF (``write_gif``) from the ``rgb_array`` render.

The episode is the one ``hdreprel eval`` would run on that seed: the same greedy controllers,
the same mask rule (the run's ``mask_noops``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import gymnasium
import numpy as np
import numpy.typing as npt

from hdreprel.agents import GreedyDQN, GreedyHDRePReL, HDRePReLAgent, Step, q_values
from hdreprel.config import TrainConfig
from hdreprel.declarations import Resize, load_declaration
from hdreprel.envs.base import ACTION_NAMES
from hdreprel.errors import CheckpointError
from hdreprel.knowledge import Field, ObservationLayout, Option
from hdreprel.learning.dqn import masked_argmax
from hdreprel.runs.build import Agent, make_env
from hdreprel.runs.evaluate import action_mask
from hdreprel.runs.folder import RunFolder
from hdreprel.runs.resume import load_run

# --- the trace -------------------------------------------------------------------------------


@dataclass(frozen=True)
class InputLiteral:
    """One observation field of an option's input, decoded: the literal it says holds
    (``at(p1,r)``), or the one it says does not (``in_taxi(p1)``, ``at(p1,_)``)."""

    field: int
    literal: str
    holds: bool
    role: bool
    """a field of the option's argument (the input's role-first part)"""
    mark: int | None = None
    """the argument mark of a field selected by an argument-free template (1: X's own)"""

    def __str__(self) -> str:
        text = self.literal if self.holds else f"{self.literal}=0"
        return text + ("*" if self.mark else "")


@dataclass(frozen=True)
class LatentReading:
    """A latent literal: what the agent's input says (the grounding network's reading; None
    where the image goes to the Q-network's CNN unread) and what the facts say."""

    literal: str
    read: str | None
    truth: str

    @property
    def agrees(self) -> bool:
        return self.read is None or self.read == self.truth

    def __str__(self) -> str:
        if self.read is None:
            return f"{self.literal}: image to the CNN, true {self.truth}"
        if self.agrees:
            return f"{self.literal}: read {self.read} = true"
        return f"{self.literal}: read {self.read} != true {self.truth}  <-- MISREAD"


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
    q_values: tuple[float, ...]
    mask: tuple[int, ...] | None
    action: int
    reward: float
    option_end: str | None
    """how the step ended the running option (``running``, ``subgoal``, ...)"""
    replan: str | None
    """why the executor replanned after this step"""
    new_plan: tuple[str, ...] | None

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
    folder = RunFolder(run)
    if not folder.config_file.exists():
        raise CheckpointError(f"{run} is not a run folder (no config.json)")
    config = TrainConfig.load(folder.config_file)
    size: dict[str, int] = {}
    if resize is not None:
        declaration = load_declaration(config.run.domain)
        arguments = declaration.resized(resize)  # refuses a flag the domain has no size for
        size = {k: v for k, v in arguments.items() if k != "max_episode_steps"}
        if config.run.agent == "dqn":
            trained = _vector_size(make_env(config))
            asked = _vector_size(make_env(config, **size))
            if asked != trained:
                raise ValueError(
                    f"{resize.flag} {resize.count}: the DQN baseline of {run} reads a vector of "
                    f"{trained} entries, and {resize.count} {declaration.size} make {asked} (only "
                    "HDRePReL's option inputs extend to more objects)"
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
    watch = _watch(watched.agent)
    obs, info = env.reset(seed=seed)
    watch.controller.reset(obs, info)
    header = TraceHeader(
        str(watched.run),
        config.run.domain,
        config.run.task,
        config.run.agent,
        watched.checkpoint,
        watched.checkpoint_step,
        seed,
        watched.size,
        config.agent.mask_noops,
        ACTION_NAMES,
    )
    steps: list[TraceStep] = []
    episode_return, end = 0.0, "cut"
    while max_steps is None or len(steps) < max_steps:
        if watch.controller.gave_up:
            end = "gave_up"
            break
        facts = frozenset(info["facts"])
        dqn, image, vector = watch.controller.policy_input(obs)
        q = q_values(dqn, [image], [vector])
        mask = action_mask(info, config.agent.mask_noops)
        action = int(masked_argmax(q, [mask])[0])
        decided = watch.before(vector, facts)
        render = str(env.render())
        next_obs, reward, terminated, truncated, next_info = env.step(action)
        step = Step(obs, action, float(reward), next_obs, next_info, terminated, truncated)
        ended = watch.after(step)
        steps.append(
            TraceStep(
                len(steps),
                render,
                tuple(sorted(facts)),
                decided.plan,
                decided.running,
                decided.inputs,
                decided.latent,
                tuple(float(x) for x in q[0].tolist()),
                None if mask is None else tuple(int(m) for m in mask),
                action,
                float(reward),
                ended.option_end,
                ended.replan,
                ended.new_plan,
            )
        )
        obs, info = next_obs, next_info
        episode_return += float(reward)
        if terminated or truncated:
            end = "done" if terminated else "truncated"
            break
    footer = TraceFooter(
        len(steps),
        episode_return,
        end,
        watch.replans(),
        str(env.render()),
        tuple(sorted(info["facts"])),
    )
    return Trace(header, tuple(steps), footer)


# --- what each agent's trace records besides the action ------------------------------------


@dataclass(frozen=True)
class _Decided:
    """A step's account before it is taken: the plan and its running option (none for the
    baseline), the option's input read back, and the grounding network's reading."""

    plan: tuple[str, ...]
    running: int | None
    inputs: tuple[InputLiteral, ...]
    latent: tuple[LatentReading, ...]


@dataclass(frozen=True)
class _Ended:
    """A step's account after it: how it ended the option, and the replan it caused."""

    option_end: str | None = None
    replan: str | None = None
    new_plan: tuple[str, ...] | None = None


class _Watch(Protocol):
    """One agent kind's part of a trace; ``trace_episode`` builds one and asks it each step."""

    @property
    def controller(self) -> GreedyHDRePReL | GreedyDQN: ...

    def before(self, vector: npt.NDArray[np.float32], facts: frozenset[str]) -> _Decided: ...

    def after(self, step: Step) -> _Ended: ...

    def replans(self) -> int | None: ...


@dataclass(frozen=True)
class _OptionWatch:
    """HDRePReL: the plan, the running option and its input; after the step, the executor's
    own account of it (what ``GreedyHDRePReL.observe`` does, keeping the option's end)."""

    agent: HDRePReLAgent
    controller: GreedyHDRePReL

    def before(self, vector: npt.NDArray[np.float32], facts: frozenset[str]) -> _Decided:
        executor = self.controller.executor
        option = executor.current
        assert option is not None
        inputs, latent = option_input(self.agent, option, vector, facts)
        return _Decided(tuple(map(str, executor.plan)), executor.index, inputs, latent)

    def after(self, step: Step) -> _Ended:
        executor = self.controller.executor
        replans = executor.replans
        done = executor.step(step.info["facts"], step.reward, step.terminated, step.truncated)
        if executor.replans == replans:
            return _Ended(done.end.value)
        return _Ended(done.end.value, executor.last_replan, tuple(map(str, executor.plan)))

    def replans(self) -> int | None:
        return self.controller.executor.replans


@dataclass(frozen=True)
class _BaselineWatch:
    """The DQN baseline: no plan, only its grounding reading of the whole vector."""

    controller: GreedyDQN

    def before(self, vector: npt.NDArray[np.float32], facts: frozenset[str]) -> _Decided:
        return _Decided((), None, (), baseline_latent(self.controller, vector, facts))

    def after(self, step: Step) -> _Ended:
        self.controller.observe(step)
        return _Ended()

    def replans(self) -> int | None:
        return None


def _watch(agent: Agent) -> _Watch:
    """The trace part for ``agent``'s kind, with its greedy controller."""
    controller = agent.greedy()
    if isinstance(controller, GreedyHDRePReL):
        assert isinstance(agent, HDRePReLAgent)
        return _OptionWatch(agent, controller)
    assert isinstance(controller, GreedyDQN)
    return _BaselineWatch(controller)


def option_input(
    agent: HDRePReLAgent, option: Option, vector: npt.NDArray[np.float32], facts: Iterable[str]
) -> tuple[tuple[InputLiteral, ...], tuple[LatentReading, ...]]:
    """``option``'s input ``vector`` read back: its structured fields as literals (role
    first, then the fields of argument-free templates with their marks), and its latent
    literals (the grounding network's reading where it has one) beside the facts' values."""
    domain, slots = agent.domain, agent.inputs.slots
    layout = domain.layout(slots)
    fields = domain.input_fields(option, slots)
    role = len(fields) - len(domain.argument_marks(option, slots))
    marks = agent.inputs.marks(option)
    n_latent = len(agent.inputs.latent_entries(option))
    latent = latent_readings(
        domain.latent_layout(),
        domain.latent_fields(option),
        vector[:n_latent] if agent.grounder is not None else None,
        facts,
    )
    literals: list[InputLiteral] = []
    offset = n_latent
    for k, index in enumerate(fields):
        f = layout.fields[index]
        mark = int(marks[k - role]) if k >= role and len(marks) else None
        literals.extend(field_literals(f, vector[offset : offset + f.width], k < role, mark))
        offset += f.width
    if offset + len(marks) != len(vector):
        raise RuntimeError(f"{option}'s input has {len(vector)} entries; its fields {offset}")
    return tuple(literals), latent


def baseline_latent(
    controller: GreedyDQN, vector: npt.NDArray[np.float32], facts: Iterable[str]
) -> tuple[LatentReading, ...]:
    """The baseline's latent readings (the front of its vector), or none without a grounding
    network."""
    grounder = controller.grounder
    if grounder is None:
        return ()
    fields = range(len(grounder.layout.fields))
    return latent_readings(grounder.layout, fields, vector[: grounder.dim], facts)


def field_literals(
    f: Field, block: npt.NDArray[np.float32], role: bool, mark: int | None
) -> list[InputLiteral]:
    """The literals one observation field's entries say hold, or the one they deny."""
    holding = sorted(f.decode(block))
    if holding:
        return [InputLiteral(f.index, lit, True, role, mark) for lit in holding]
    return [InputLiteral(f.index, f.template, False, role, mark)]


def latent_readings(
    layout: ObservationLayout,
    fields: Iterable[int],
    latent: npt.NDArray[np.float32] | None,
    facts: Iterable[str],
) -> tuple[LatentReading, ...]:
    """Each latent field of ``fields``: the cell the latent entries ``latent`` hold (a one-hot
    row, then a one-hot column, per field, in the order of ``fields``; None: not read) beside
    the one the facts give."""
    truth = layout.encode(facts)
    readings = []
    offset = 0
    for index in fields:
        f = layout.fields[index]
        true = f.decode(truth[f.offset : f.offset + f.width])
        read = None
        if latent is not None:
            scale = f.scale
            rows, cols = (
                latent[offset : offset + scale],
                latent[offset + scale : offset + 2 * scale],
            )
            offset += 2 * scale
            read = (
                f.cell_fact(int(rows.argmax()), int(cols.argmax()))
                if rows.max() > 0.5
                else "nowhere"
            )
        literal = "img:" + f.template
        readings.append(LatentReading(literal, read, min(true) if true else "nowhere"))
    return tuple(readings)


# --- text --------------------------------------------------------------------------------------


def format_header(header: TraceHeader) -> str:
    extra = "".join(f", {count} {parameter}" for parameter, count in header.size.items())
    return (
        f"{header.agent} on {header.domain} task {header.task}{extra}: {header.checkpoint} "
        f"networks (step {header.checkpoint_step}), greedy episode of seed {header.seed}"
        f"{', masked actions' if header.mask_noops else ''}\n"
        "Q-values: [chosen], (masked out)"
    )


def format_step(step: TraceStep, actions: Sequence[str]) -> str:
    """One step of a trace as text."""
    lines = [f"--- step {step.step} " + "-" * 40, step.render.rstrip("\n")]
    if step.plan:
        marked = [f"[{o}]" if i == step.running else o for i, o in enumerate(step.plan)]
        lines.append("plan: " + " ; ".join(marked))
        own = [str(i) for i in step.inputs if i.role]
        rest = [str(i) for i in step.inputs if not i.role and i.holds]
        lines.append(f"input of {step.option}: " + "  ".join(own))
        if rest:
            absent = sum(1 for i in step.inputs if not i.role and not i.holds)
            tail = f"  ({absent} absent)" if absent else ""
            lines.append("  and: " + "  ".join(rest) + tail)
    lines.extend(f"latent {r}" for r in step.latent)
    q = []
    for a, value in enumerate(step.q_values):
        text = f"{actions[a]} {value:.2f}"
        if a == step.action:
            text = f"[{text}]"
        elif step.mask is not None and any(step.mask) and not step.mask[a]:
            text = f"({text})"
        q.append(text)
    lines.append("Q: " + "  ".join(q))
    outcome = f"action {actions[step.action]}, reward {step.reward:+.2f}"
    if step.option_end is not None:
        outcome += f"; {step.option}: {step.option_end}"
    lines.append(outcome)
    if step.replan is not None:
        plan = " ; ".join(step.new_plan or ()) or "none (the agent gives up)"
        lines.append(f"REPLAN: {step.replan}; new plan: {plan}")
    return "\n".join(lines)


def format_footer(footer: TraceFooter) -> str:
    ends = {
        "done": "the task is done",
        "truncated": "the episode was truncated",
        "gave_up": "no plan reaches the goal from here",
        "cut": "cut off by --steps",
    }
    replans = "" if footer.replans is None else f", {footer.replans} replans"
    return (
        "--- end " + "-" * 42 + "\n" + footer.render.rstrip("\n") + "\n"
        f"{ends[footer.end]} after {footer.steps} steps: return {footer.episode_return:.2f}"
        f"{replans}"
    )


def format_trace(trace: Trace) -> str:
    """The whole trace as text."""
    parts = [format_header(trace.header)]
    parts.extend(format_step(s, trace.header.actions) for s in trace.steps)
    parts.append(format_footer(trace.footer))
    return "\n".join(parts) + "\n"


# --- the animation ---------------------------------------------------------------------------


def check_writable(path: Path) -> None:
    """Raise a ValueError now, before an episode is run, where ``path`` cannot be written."""
    if path.is_dir():
        raise ValueError(f"--gif {path} is a folder, not a file")
    parent = path.parent
    if not parent.is_dir():
        raise ValueError(f"--gif {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"--gif {path}: not writable")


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


def frame_captions(trace: Trace) -> list[tuple[str, str]]:
    """Two caption lines per frame: the reset's, then each step's (running option, action,
    reward, return so far)."""
    first = trace.steps[0].plan if trace.steps else ()
    captions = [("reset", "plan: " + " ; ".join(first) if first else "")]
    total = 0.0
    for s in trace.steps:
        total += s.reward
        captions.append(
            (
                f"step {s.step + 1}  {s.option or ''}".rstrip(),
                f"{trace.header.actions[s.action]}  r {s.reward:+.1f}  R {total:+.1f}",
            )
        )
    return captions


def write_gif(
    path: Path,
    frames: Sequence[npt.NDArray[np.uint8]],
    captions: Sequence[tuple[str, str]],
    fps: float = 4.0,
) -> None:
    """An animated GIF of ``frames``, each with its two caption lines written above it."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default()
    strip = 26
    images = []
    for frame, (top, bottom) in zip(frames, captions, strict=True):
        picture = Image.new("RGB", (frame.shape[1], frame.shape[0] + strip), "white")
        picture.paste(Image.fromarray(frame), (0, strip))
        draw = ImageDraw.Draw(picture)
        draw.text((3, 1), top, fill="black", font=font)
        draw.text((3, 13), bottom, fill="black", font=font)
        images.append(picture)
    try:
        images[0].save(
            path,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=int(1000 / fps),
            loop=0,
        )
    except OSError as e:
        raise ValueError(f"--gif {path}: {e.strerror or e}") from e
