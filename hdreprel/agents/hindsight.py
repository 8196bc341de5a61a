"""Hindsight subgoals: every cell go_to(axe) walks through is where some axe could have lain
(ours, not the paper's).

Craftworld's go_to(X) earns t_R only on the step that reaches X; a random walk on a 10x10 map
does so on well under 1% of its steps, and the subgoal transitions were too rare for the
network ever to learn them (docs/history.md#how-make_bread-got-there). Where the domain
file allows it (``observation:option_hindsight/6``: beta pairs the agent's latent cell with
the option argument's cell, and the argument's cell steers nothing), a finished run of the
option is replayed with the argument moved: for step t and a later step j of the run, the argument's
first instance is put on the cell the agent reached at step j, in the observations before
and after step t. The step earns t_R + R and ends the option if it reaches that cell, R
otherwise (Andrychowicz et al. 2017, hindsight experience replay, "future" goals). The image
does not draw the argument (the rule refuses arguments that steer the agent, the ones an
image of obstacles shows), so the relabelled observation is one the environment could show.

Where reaching the cell does more (``HindsightRule.unless``: walking into wheat with an axe
makes bread and ends make_bread), a relabelled step that reaches it earns what the
environment paid the last time the option really reached its subgoal under that condition
(the environments are deterministic: -1 + 30, always); until the option has done so once,
such states are not replayed for it: the other ways tried taught wrong values there
(docs/history.md#how-make_bread-got-there).

The goals come from ``per_step`` evenly spread steps of the rest of the run, the step
itself first: no random numbers, so a run stays a function of its seed. They go in turn to
the running option and to the other groundings of its lifted option that could have run
(the same network learns them all: hdreprel.agents, "learning from every grounding"), so a
go_to(wheat) holding an axe is replayed as go_to(hammer) with a hammer where the agent went,
also before its own first success. A grounding whose argument took part in the step (the
agent picked it up) is not replayed for it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from hdreprel.agents.executor import option_return
from hdreprel.knowledge import Domain, Option

Vector = npt.NDArray[np.float32]


@dataclass(frozen=True)
class HindsightRule:
    """Where an option's subgoal lives: the agent's cell among the latent values (``cell``,
    two entries of ``Domain.latent_layout().encode``) and the option argument's first
    instance in the object vector (``target``, two entries with the same codec); ``unless``:
    sets of facts under which reaching the argument's cell does more (go_to(wheat) holding an
    axe: walking into wheat makes bread and ends the task), so that a relabelled step there
    must earn what the environment really pays for it (``SegmentStep.targets``)."""

    cell: slice
    target: slice
    unless: tuple[frozenset[str], ...] = ()
    only: frozenset[str] = frozenset()
    """facts that must all hold for a state to be relabelled (the argument steers the agent
    elsewhere: Craftworld's rock, unless a hammer is in hand)"""
    drawn: Drawn | None = None
    """where the image draws the argument: a relabelled observation moves its pixel"""

    def conditions(self, facts: frozenset[str]) -> list[frozenset[str]]:
        """The sets of ``unless`` that hold in a state with ``facts``."""
        return [condition for condition in self.unless if condition <= facts]

    def admits(self, facts: frozenset[str]) -> bool:
        """Whether a state with ``facts`` may be relabelled at all (``only`` holds)."""
        return self.only <= facts


@dataclass
class HindsightRules:
    """Each option's ``HindsightRule`` (None where the domain file allows no hindsight), as
    the domain file declares it (``observation:option_hindsight/8``) for observations of
    ``slots`` object slots; asked of Prolog once per option."""

    domain: Domain
    slots: int
    _rules: dict[Option, HindsightRule | None] = field(default_factory=dict)

    def __call__(self, option: Option) -> HindsightRule | None:
        if option not in self._rules:
            self._rules[option] = self._rule(option)
        return self._rules[option]

    def _rule(self, option: Option) -> HindsightRule | None:
        found = self.domain.hindsight(option, self.slots)
        if found is None:
            return None
        cell = self.domain.latent_layout().fields[found.latent]
        layout = self.domain.layout(self.slots)
        target = layout.fields[found.fields[0]]
        drawn = None
        if found.drawn:  # every object instance's cell, to keep obstacles alone
            occupants = [
                (f.offset, f.offset + 1)
                for f in layout.fields
                if f.codec == "cell" and f.scale == target.scale
            ]
            drawn = Drawn(target.scale, np.asarray(occupants, dtype=np.int64))
        return HindsightRule(
            slice(cell.offset, cell.offset + cell.width),
            slice(target.offset, target.offset + target.width),
            found.unless,
            found.only,
            drawn,
        )


@dataclass(frozen=True)
class Drawn:
    """How to move an argument that the image draws on its cell, one pixel per cell: the
    scale of the cell codec (a code ``(r + 1) / scale`` is pixel row ``r``), and the vector
    entries of every object instance's cell (``occupants``, pairs of entries), so that a
    goal cell holding another object is refused (an obstacle never shares its cell)."""

    scale: int
    occupants: npt.NDArray[np.int64]
    """shape (k, 2): the two entries of each cell field of the object vector"""


class SegmentStep(NamedTuple):
    """One environment step of a running option, as hindsight replays it."""

    objects: Vector
    next_objects: Vector
    image: Vector | None
    next_image: Vector | None
    latent: Vector | None
    """the true latent input vector before the step (empty without a grounding network; None
    in checkpoints of runs before hdreprel.agents.latents)"""
    next_latent: Vector | None
    action: int
    reward: float
    """the environment's reward"""
    cell: Vector
    """the agent's cell before the step, in the target's codec"""
    next_cell: Vector
    targets: tuple[tuple[Any, slice, float | None, Drawn | None], ...]
    """the groundings this step may be replayed for (the running option's and its siblings'),
    each with where its argument's first instance is in the object vector, the
    environment's reward for reaching it (None: this step's own), and how the image draws
    the argument (None: it does not)"""
    next_mask: npt.NDArray[np.integer[Any]] | None = None
    """the environment's action mask after the step (None in checkpoints of runs before
    masked targets), kept for the relabelled next state too: its own mask can differ only
    at or beside the argument's two cells
    (docs/design.md#greedy-actions-that-change-the-state)"""


class Relabelled(NamedTuple):
    """A step of a run, seen as a step of a grounding whose argument lay elsewhere."""

    grounding: Any
    objects: Vector
    next_objects: Vector
    step: SegmentStep
    reward: float
    done: bool
    image: Vector | None = None
    """the relabelled images, where the image draws the argument (None: the step's own)"""
    next_image: Vector | None = None


@dataclass
class HindsightSegment:
    """The steps of the option running now; ``relabel`` empties it at the option's end."""

    per_step: int
    steps: list[SegmentStep] = field(default_factory=list)

    def add(self, step: SegmentStep) -> None:
        self.steps.append(step)

    def relabel(self, subgoal_reward: float) -> Iterator[Relabelled]:
        """The relabelled steps of the finished run, then an empty segment. A step's goals go
        to its groundings in turn (goal k of step t to grounding t + k, cyclically). A goal
        cell that the agent stood on before the step is skipped (the option would have ended
        there)."""
        steps, self.steps = self.steps, []
        last = len(steps) - 1
        for t, step in enumerate(steps):
            goals = sorted(
                {
                    round(t + (last - t) * i / max(1, self.per_step - 1))
                    for i in range(self.per_step)
                }
            )
            if not step.targets:
                continue
            for k, j in enumerate(goals):
                goal = steps[j].next_cell
                if np.array_equal(goal, step.cell):
                    continue
                reached = bool(np.array_equal(goal, step.next_cell))
                grounding, target, reach_reward, *rest = step.targets[(t + k) % len(step.targets)]
                drawn: Drawn | None = rest[0] if rest else None
                images: tuple[Vector | None, Vector | None] = (None, None)
                if drawn is not None:
                    moved = _moved_pixel(step, target, goal, reached, drawn)
                    if moved is None:
                        continue
                    images = moved
                paid = step.reward if reach_reward is None or not reached else reach_reward
                # the run goes on after the step (a step that ended the task is not kept),
                # and only the moved goal ends the relabelled option
                reward, done = option_return(paid, reached, False, False, subgoal_reward)
                yield Relabelled(
                    grounding,
                    _moved(step.objects, target, goal),
                    _moved(step.next_objects, target, goal),
                    step,
                    reward,
                    done,
                    *images,
                )

    def state_dict(self) -> dict[str, Any]:
        return {"steps": [tuple(s) for s in self.steps]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.steps = [SegmentStep(*s) for s in state["steps"]]


def _moved(objects: Vector, target: slice, cell: Vector) -> Vector:
    moved: Vector = objects.copy()
    moved[target] = cell
    return moved


def _moved_pixel(
    step: SegmentStep, target: slice, goal: Vector, reached: bool, drawn: Drawn
) -> tuple[Vector, Vector] | None:
    """The step's images with the argument drawn on ``goal`` instead of its own cell, or None
    where that would show no state the environment could produce: the argument is not on the
    map, or another object lies on ``goal`` before or after the step.

    The argument's cell shows it alone (nothing shares an obstacle's cell, and the agent
    never stands on one: the step did not change the argument), and ``goal`` holds neither
    object nor agent before the step (the agent is elsewhere then), so its pixel there is
    the empty one. Before the step, and after it where it misses ``goal``, the two pixels
    swap; a step that reaches ``goal`` walks into the argument, which is gone then (the rock
    breaks): the argument's old cell shows empty, ``goal`` the agent, as the step's own next
    image does."""
    if step.image is None or step.next_image is None:
        return None
    here = step.objects[target]
    if np.any(here <= 0) or np.array_equal(here, goal):
        return None
    for objects in (step.objects, step.next_objects):
        cells = objects[drawn.occupants]  # (k, 2)
        if np.any(np.all(cells == goal, axis=1)):
            return None  # another object lies there (the argument itself is not there)
    r0, c0 = (round(float(x) * drawn.scale) - 1 for x in here)  # the argument's pixel
    r1, c1 = (round(float(x) * drawn.scale) - 1 for x in goal)
    image, next_image = step.image.copy(), step.next_image.copy()  # (channels, rows, cols)
    empty = step.image[:, r1, c1].copy()
    image[:, r1, c1] = step.image[:, r0, c0]
    image[:, r0, c0] = empty
    if reached:
        next_image[:, r0, c0] = empty
    else:
        next_image[:, r1, c1] = step.next_image[:, r0, c0]
        next_image[:, r0, c0] = step.next_image[:, r1, c1]
    return image, next_image
