"""Craftworld's world and its maps: the object types and tasks, the object counts and fixed
layouts a caller may give (checked), and the test a random map must pass to be played.

:class:`hdreprel.envs.craftworld.CraftworldEnv` (whose docstring is the spec) draws the maps;
this module holds what needs no environment state: the constants, the argument parsers and
the solvability test, on a map given as each cell's object type.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hdreprel.envs.base import check_option_keys, move_table, parse_cell

SIZE = 10
OBJECT_TYPES = ("rock", "hammer", "tree", "axe", "bread", "wood", "house", "wheat")
"""Object types in vector order."""
HOLDABLE = frozenset({"axe", "hammer", "wood"})
SLOTS_PER_TYPE = 3
"""Instance slots per type in the vector, and the most objects of one type."""
TASK_NAMES = ("make_bread", "build_house", "break_rock")
VECTOR_SIZE = len(OBJECT_TYPES) * SLOTS_PER_TYPE * 2

ROCK, HAMMER, TREE, AXE, BREAD, WOOD, HOUSE, WHEAT = range(len(OBJECT_TYPES))

MOVES = move_table(SIZE, SIZE)
"""Each cell's neighbour cell per move action (the cell itself off the grid)."""
# The tool each task needs.
_TASK_TOOL = {"make_bread": AXE, "build_house": HAMMER, "break_rock": HAMMER}
EMPTY = -1
"""The kind of a cell no object lies on, and the held kind of empty hands."""


def solvable(task: str, kinds: Sequence[int], counts: Sequence[int], held: int, agent: int) -> bool:
    """A sufficient test that ``task`` can be done on a map: ``kinds`` each cell's object type
    (:data:`EMPTY`: none), ``counts`` the objects per type, ``held`` the held type, ``agent``
    the agent's cell.

    Phase 1, hands empty: the tool must be reachable without entering a rock or tree.
    Phase 2, holding the tool: a target must be reachable from the tool without entering a
    cell the tool would change or be stopped by (other than the target itself).
    A held object that is not the tool can be dropped where the agent stands (empty).
    """
    tool = _TASK_TOOL[task]
    obstacles = {ROCK, TREE}
    if task == "break_rock" and counts[HOUSE] + counts[WOOD] > SLOTS_PER_TYPE:
        obstacles.add(WOOD)  # a hammer might meet a wood it may not turn into a house
    if task == "make_bread":
        targets = {WHEAT}
    elif task == "build_house":
        targets = {WOOD} | ({TREE} if counts[WOOD] < SLOTS_PER_TYPE else set())
    else:
        targets = {ROCK}
    if held == tool:
        starts = [agent]
    else:
        phase1 = reachable(agent, [kind in (ROCK, TREE) for kind in kinds])
        starts = [cell for cell in phase1 if kinds[cell] == tool]
    blocked = [kind in obstacles for kind in kinds]
    for start in starts:
        region = reachable(start, blocked)
        for cell in region:
            if kinds[cell] in targets or any(kinds[nxt] in targets for nxt in MOVES[cell]):
                return True
    return False


def reachable(start: int, blocked: list[bool]) -> set[int]:
    """Cells reachable from ``start`` by moves that never enter a ``blocked`` cell."""
    seen = {start}
    frontier = [start]
    while frontier:
        cell = frontier.pop()
        for nxt in MOVES[cell]:
            if nxt not in seen and not blocked[nxt]:
                seen.add(nxt)
                frontier.append(nxt)
    return seen


def parse_counts(objects: Mapping[str, int] | None) -> list[int]:
    """Counts per type in vector order from the ``objects`` argument (left-out types: 1)."""
    counts = [1] * len(OBJECT_TYPES)
    if objects is None:
        return counts
    if not isinstance(objects, Mapping):
        raise ValueError(f"objects must be a mapping of type name to count, got {objects!r}")
    for name, count in objects.items():
        if name not in OBJECT_TYPES:
            raise ValueError(
                f"objects: unknown type {name!r}; known types: {', '.join(OBJECT_TYPES)}"
            )
        if (
            isinstance(count, bool)
            or not isinstance(count, (int, np.integer))
            or not 0 <= count <= SLOTS_PER_TYPE
        ):
            raise ValueError(
                f"objects[{name!r}] must be an int from 0 to {SLOTS_PER_TYPE}, got {count!r}"
            )
        counts[OBJECT_TYPES.index(name)] = int(count)
    return counts


def check_task_possible(task: str, counts: list[int]) -> None:
    """Raise a ValueError when the random maps of ``counts`` could never complete ``task``."""
    needs: list[tuple[bool, str]]
    if task == "make_bread":
        needs = [
            (counts[AXE] >= 1, "an axe"),
            (counts[WHEAT] >= 1, "a wheat"),
            (counts[BREAD] < SLOTS_PER_TYPE, f"fewer than {SLOTS_PER_TYPE} breads"),
        ]
    elif task == "build_house":
        needs = [
            (counts[HAMMER] >= 1, "a hammer"),
            (counts[WOOD] + counts[TREE] >= 1, "a wood or a tree"),
            (counts[HOUSE] < SLOTS_PER_TYPE, f"fewer than {SLOTS_PER_TYPE} houses"),
        ]
    else:
        needs = [(counts[HAMMER] >= 1, "a hammer"), (counts[ROCK] >= 1, "a rock")]
    for met, what in needs:
        if not met:
            given = {name: count for name, count in zip(OBJECT_TYPES, counts, strict=True)}
            raise ValueError(f"task {task!r} needs {what} on the map; objects are {given}")


def parse_placed_objects(given: object, holding: int) -> list[tuple[int, int]]:
    """``(type, cell)`` pairs in slot order from ``options["objects"]``, checked."""
    if not isinstance(given, Mapping):
        raise ValueError(
            f"options['objects'] must be a mapping of type name to cells, got {given!r}"
        )
    placed: list[tuple[int, int]] = []
    seen: dict[int, str] = {}
    for name, cells in given.items():
        if name not in OBJECT_TYPES:
            raise ValueError(
                f"options['objects']: unknown type {name!r}; known types: {', '.join(OBJECT_TYPES)}"
            )
        if not isinstance(cells, Sequence) or isinstance(cells, (str, bytes)):
            raise ValueError(f"options['objects'][{name!r}] must be a list of cells, got {cells!r}")
        kind = OBJECT_TYPES.index(name)
        total = len(cells) + (holding == kind)
        if total > SLOTS_PER_TYPE:
            raise ValueError(
                f"options['objects'][{name!r}]: {total} objects of a type (counting a held one), "
                f"at most {SLOTS_PER_TYPE}"
            )
        for index, value in enumerate(cells):
            row, col = parse_cell(value, f"options['objects'][{name!r}][{index}]", SIZE, SIZE)
            cell = row * SIZE + col
            if cell in seen:
                raise ValueError(
                    f"options['objects']: {name} and {seen[cell]} are both on {(row, col)}; "
                    "objects need distinct cells"
                )
            seen[cell] = name
            placed.append((kind, cell))
    return placed


def parse_layout_options(
    options: Mapping[str, Any] | None,
) -> tuple[int | None, list[tuple[int, int]] | None, int]:
    """Agent cell, ``(type, cell)`` objects in slot order, and held type (-1: none) that
    ``options`` fixes (None where free)."""
    if options is None:
        return None, None, -1
    check_option_keys(options, ("agent", "objects", "holding"))
    holding = -1
    if "holding" in options:
        name = options["holding"]
        if not isinstance(name, str) or name not in HOLDABLE:
            raise ValueError(
                f"options['holding'] {name!r} is not a holdable type "
                f"({', '.join(sorted(HOLDABLE))})"
            )
        holding = OBJECT_TYPES.index(name)
    placed = None
    if "objects" in options:
        placed = parse_placed_objects(options["objects"], holding)
    agent = None
    if "agent" in options:
        row, col = parse_cell(options["agent"], "options['agent']", SIZE, SIZE)
        agent = row * SIZE + col
        for kind, cell in placed or ():
            if cell == agent and kind in (ROCK, TREE):
                raise ValueError(
                    f"options['agent'] {(row, col)} is on a {OBJECT_TYPES[kind]}, which "
                    "the agent can never stand on"
                )
    return agent, placed, holding
