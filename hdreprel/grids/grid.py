"""An experiment grid: a TOML file naming tasks, agents and seeds, read into one run per cell.

    [grid]
    agents = ["hdreprel", "dqn", "planner-only"]
    seeds = [0, 1, 2, 3, 4]

    [train]                      # any `hdreprel train` flag, for every run of the grid
    eval_every = 5000

    [tasks.taxi-1]
    domain = "taxi"
    task = "1"
    steps = 50000
    figure = "taxi"              # the report's figure and panel the task's curves go in
    panel = "task 1"
    why = "both agents plateau at 1.00 by 40K"
    zero_shot = { passengers = [2, 3, 5], episodes = 100 }   # the domain's declared size

    [tasks.taxi-1to2]            # +T: each seed's run starts from the same seed's taxi-1 run
    from = "taxi-1"
    domain = "taxi"
    task = "2"
    steps = 30000
    figure = "taxi"
    panel = "task 2"
    [tasks.taxi-1to2.train]      # flags for this task's runs only
    eval_every = 2500

    [agents.planner-only]        # an agent variant: an agent of AGENTS with train flags of
    agent = "hdreprel"           # its own, run under its own name (taxi-1/planner-only-s0);
    label = "HDRePReL, planner only"   # a plain name of AGENTS needs no table
    abstraction = "full"

    [report]
    pairs = [["hdreprel", "dqn"]]   # P(improvement) of the first over the second, per task

A task's ``domain`` is a bundled domain's name or the path of a domain file, relative to the
grid file. ``zero_shot`` evaluates a task's finished runs on other sizes of its environment:
its key is the size parameter that the domain's declaration names (taxi: ``passengers``).
A variant's flags come last: over the domain's preset, ``[train]`` and the task's own table.
``[report] pairs`` names the agents (the grid's, or any of AGENTS, which another grid's
results folder may hold) whose probability of improvement the report gives; without it,
HDRePReL against each other agent of the grid. ``[report] lengths = true`` adds each cell's
greedy episode length at the end, against the shortest episodes possible; ``[report] updates
= true`` the learners' updates to the first evaluation at 95% and over the run.
Every mistake is a GridError that names the file and the key, raised before any run starts.
Reading a grid starts nothing: Ray is ``hdreprel.grids.experiment``'s.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hdreprel.config import AGENTS, SB3_AGENTS, TrainConfig, transfer_config
from hdreprel.config_checks import FlagError
from hdreprel.declarations import Declaration, Resize, is_domain_path, load_declaration
from hdreprel.errors import ConfigError, FileKeyError
from hdreprel.files import write_atomic
from hdreprel.tomlcheck import TomlFile, is_int
from hdreprel.train_flags import table_flags

GRID_KEYS = ("grid", "train", "tasks", "agents", "report")
TASK_KEYS = ("domain", "task", "steps", "from", "figure", "panel", "why", "train", "zero_shot")
SET_BY_GRID = ("domain", "task", "agent", "seed", "steps")
"""Config fields a grid sets from its own keys, never through a ``train`` table."""
VARIANT_KEYS = ("agent", "label")
REPORT_SECTIONS = ("lengths", "updates")
"""The report's optional sections, each a ``[report]`` key set to true
(hdreprel.grids.lengths, hdreprel.grids.updates)."""
"""The keys of an ``[agents.NAME]`` table besides its train flags."""
_FOLDER_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
EPISODE_STEPS = 200
"""The length limit of a finished run's recorded greedy episode: a successful one is far
shorter (taxi task 3 takes about 60 steps), and a failing baseline's full 1000 steps would make
a 1.6 MB GIF."""


class GridError(FileKeyError):
    """A grid file that cannot be run: names the file and the key at fault."""


@dataclass(frozen=True)
class ZeroShot:
    """Greedy evaluations of a task's finished runs on other sizes of its environment."""

    parameter: str
    """The environment argument that sets the size: the domain's declared one."""
    sizes: tuple[int, ...]
    episodes: int

    def to_json(self) -> dict[str, Any]:
        """As the grid file writes it: ``{"passengers": [2, 3], "episodes": 100}``."""
        return {self.parameter: list(self.sizes), "episodes": self.episodes}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> ZeroShot:
        (parameter,) = (key for key in data if key != "episodes")
        return cls(parameter, tuple(data[parameter]), int(data["episodes"]))


@dataclass(frozen=True)
class GridAgent:
    """An agent a grid runs, under its own name: one of AGENTS as it is, or a variant of one
    (an ``[agents.NAME]`` table: the agent, a label, train flags of its own)."""

    name: str
    """The name the grid, its run folders (``NAME-s0``) and the report give it."""
    agent: str
    """The config's agent, one of AGENTS."""
    label: str
    """The report's name for it; "" for the agent's own (HDRePReL, DQN)."""
    train: Mapping[str, Any]
    """Its train flags, over the task's."""

    @property
    def is_variant(self) -> bool:
        return self.name != self.agent

    def to_json(self) -> dict[str, Any]:
        return {"agent": self.agent, "label": self.label, "train": dict(self.train)}


def default_pairs(agents: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """The pairs a grid without ``[report] pairs`` compares: HDRePReL against each other agent
    it runs (none where it runs no HDRePReL)."""
    if "hdreprel" not in agents:
        return ()
    return tuple(("hdreprel", a) for a in agents if a != "hdreprel")


@dataclass(frozen=True)
class GridTask:
    """One task of a grid: a (domain, task) preset, a step budget, where its curves go."""

    name: str
    domain: str
    task: str
    steps: int
    source: str | None
    """The grid task whose same-agent, same-seed run each run of this one starts from (+T)."""
    figure: str
    panel: str
    why: str
    train: Mapping[str, Any]
    zero_shot: ZeroShot | None


@dataclass(frozen=True)
class GridRun:
    """One cell of the grid: a task, an agent and a seed, with the whole config it trains."""

    task: GridTask
    agent: str
    """The grid's name of its agent: one of AGENTS or a variant's (``GridAgent.name``)."""
    seed: int
    config: TrainConfig
    episode: bool = False
    """Whether its greedy episode goes into the report (the grid's first seed)."""

    @property
    def name(self) -> str:
        """``<task>/<agent>-s<seed>``: the run's folder below the grid's output folder."""
        return f"{self.task.name}/{self.agent}-s{self.seed}"

    @property
    def source(self) -> str | None:
        """The name of the run this one starts from (+T), or None."""
        if self.task.source is None:
            return None
        return f"{self.task.source}/{self.agent}-s{self.seed}"


@dataclass(frozen=True)
class Grid:
    """A grid file read and checked: its tasks and runs in file order (sources first)."""

    file: Path
    name: str
    tasks: tuple[GridTask, ...]
    runs: tuple[GridRun, ...]
    agents: tuple[GridAgent, ...] = ()
    pairs: tuple[tuple[str, str], ...] = ()
    """The (agent, baseline) pairs whose probability of improvement the report gives."""
    sections: tuple[str, ...] = ()
    """The report's optional sections the ``[report]`` table turns on (REPORT_SECTIONS)."""

    def run(self, name: str) -> GridRun:
        return next(r for r in self.runs if r.name == name)

    def select(self, names: Sequence[str]) -> tuple[GridRun, ...]:
        """The runs of the tasks ``names`` and of the tasks they start from (+T), in grid
        order; a name that is no task of the grid, or no name, is a GridError."""
        by_name = {t.name: t for t in self.tasks}
        if not names:
            known = ", ".join(by_name)
            raise GridError(self.file, "", f"--tasks names no task, so no run (the tasks: {known})")
        chosen: set[str] = set()
        for name in names:
            if name not in by_name:
                known = ", ".join(by_name)
                raise GridError(self.file, "", f"--tasks: no task {name!r} (the tasks: {known})")
            task: GridTask | None = by_name[name]
            while task is not None and task.name not in chosen:
                chosen.add(task.name)
                task = by_name[task.source] if task.source is not None else None
        return tuple(r for r in self.runs if r.task.name in chosen)

    def to_json(self) -> dict[str, Any]:
        """What the report needs: the tasks, and each run's expected config."""
        return {
            "file": str(self.file),
            "name": self.name,
            "tasks": [
                {
                    **{k: v for k, v in dataclasses.asdict(t).items() if k != "train"},
                    "zero_shot": None if t.zero_shot is None else t.zero_shot.to_json(),
                    "train": dict(t.train),
                }
                for t in self.tasks
            ],
            "agents": {a.name: a.to_json() for a in self.agents},
            "pairs": [list(p) for p in self.pairs],
            # only where asked for: the grid.json of an older grid stays as it was written
            **dict.fromkeys(self.sections, True),
            "runs": {
                r.name: {
                    "task": r.task.name,
                    "agent": r.agent,
                    "seed": r.seed,
                    "source": r.source,
                    "config": r.config.to_json(),
                }
                for r in self.runs
            },
        }

    def save(self, path: Path) -> None:
        """Write grid.json at ``path`` (its folder made), whole or not at all."""
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps(self.to_json(), indent=2) + "\n")


def load_grid(path: Path) -> Grid:
    """Read and check the grid file at ``path``; a GridError names what is wrong."""
    toml = TomlFile(path, GridError)
    data = toml.read("the grid file")
    toml.keys("", data, GRID_KEYS)
    header = toml.table("grid", data.get("grid", {}))
    toml.keys("grid", header, ("agents", "seeds", "name"))
    names = _string_list(toml, "grid.agents", header.get("agents", list(AGENTS)))
    variants = toml.table("agents", data.get("agents", {}))
    seeds = header.get("seeds", [0])
    toml.expect(
        "grid.seeds",
        seeds,
        isinstance(seeds, list) and bool(seeds) and all(is_int(s) and s >= 0 for s in seeds),
        "a non-empty list of seeds >= 0",
    )
    for key, values in (("grid.agents", names), ("grid.seeds", seeds)):
        if len(set(values)) != len(values):
            toml.fail(key, f"names a value twice, so two runs would share a name: {values}")
    name = header.get("name", path.stem)
    _folder_name(toml, "grid.name" if "name" in header else "", name, "the grid")
    common = _train_flags(toml, "train", data.get("train", {}))
    try:  # a flag of the whole grid out of range is named where it is written
        TrainConfig.of(**common)
    except ConfigError as e:
        toml.fail(f"train.{e.field}", str(e))
    agents = [_agent(toml, i, n, variants.get(n), common) for i, n in enumerate(names)]
    for variant in variants:
        if variant not in names:
            toml.fail(
                f"agents.{variant}", f"{variant!r} is not in grid.agents ({', '.join(names)})"
            )
    report = toml.table("report", data.get("report", {}))
    toml.keys("report", report, ("pairs", *REPORT_SECTIONS))
    pairs = _pairs(toml, report, names)
    for section in REPORT_SECTIONS:
        on = report.get(section, False)
        toml.expect(f"report.{section}", on, isinstance(on, bool), "true or false")
    sections = tuple(s for s in REPORT_SECTIONS if report.get(s, False))
    tasks_table = toml.table("tasks", data.get("tasks", {}))
    if not tasks_table:
        toml.fail("tasks", "the grid has no tasks")
    for task_name in tasks_table:
        _folder_name(toml, f"tasks.{task_name}", task_name, "a task")
    tasks = [_task(toml, name_, spec, common) for name_, spec in tasks_table.items()]
    _one_module_each(toml, tasks)
    by_name = {t.name: t for t in tasks}
    for t in tasks:
        if t.source is None:
            continue
        key = f"tasks.{t.name}.from"
        if t.source not in by_name:
            toml.fail(key, f"{t.source!r} is not a task of this grid")
        if by_name[t.source].domain != t.domain:
            toml.fail(key, f"a {by_name[t.source].domain} task cannot start a {t.domain} task")
    ordered = _sources_first(toml, tasks, by_name)
    runs: list[GridRun] = []
    configs: dict[str, TrainConfig] = {}
    for t in ordered:
        for agent in agents:
            for seed in seeds:
                config = _config(toml, t, agent, int(seed))
                run = GridRun(t, agent.name, int(seed), config, episode=seed == seeds[0])
                if run.source is not None:
                    given = {**t.train, **agent.train}
                    run = dataclasses.replace(
                        run, config=transfer_config(config, configs[run.source], given)
                    )
                configs[run.name] = run.config
                runs.append(run)
    return Grid(path, name, tuple(ordered), tuple(runs), tuple(agents), pairs, sections)


def _agent(toml: TomlFile, index: int, name: str, spec: Any, common: dict[str, Any]) -> GridAgent:
    """``grid.agents[index]``: one of AGENTS, or the variant its ``[agents.NAME]`` table
    defines (``spec``)."""
    known = ", ".join(AGENTS)
    if spec is None:
        if name not in AGENTS:
            toml.fail(
                f"grid.agents[{index}]",
                f"unknown agent {name!r}; known: {known}, or a variant defined in an "
                f"[agents.{name}] table",
            )
        return GridAgent(name, name, "", {})
    where = f"agents.{name}"
    spec = toml.table(where, spec)
    label = spec.get("label", "")
    toml.expect(f"{where}.label", label, isinstance(label, str), "a string")
    if name in AGENTS:  # the agent as it is: its table may only name it for the report
        toml.keys(where, spec, ("label",))
        return GridAgent(name, name, label, {})
    _folder_name(toml, where, name, "an agent variant")
    if "agent" not in spec:
        toml.fail(f"{where}.agent", f"missing: the agent {name!r} is a variant of ({known})")
    agent = spec["agent"]
    if agent not in AGENTS:
        toml.fail(f"{where}.agent", f"unknown agent {agent!r}; known: {known}")
    flags = _train_flags(toml, where, {k: v for k, v in spec.items() if k not in VARIANT_KEYS})
    if flags.get("sb3") and agent not in SB3_AGENTS:
        toml.fail(
            f"{where}.sb3",
            f"a variant of {agent} takes no Stable-Baselines3 settings (only "
            f"{', '.join(SB3_AGENTS)} do)",
        )
    try:  # a variant's flag out of range is named where it is written
        TrainConfig.of(**{**common, **flags, "agent": agent})
    except ConfigError as e:
        toml.fail(f"{where}.{e.field}" if e.field in flags else where, str(e))
    return GridAgent(name, agent, label, flags)


def _pairs(toml: TomlFile, table: Any, names: list[str]) -> tuple[tuple[str, str], ...]:
    """The ``[report]`` table's ``pairs``: two different agents each, of the grid or of
    AGENTS; without it, ``default_pairs``."""
    if "pairs" not in table:
        return default_pairs(names)
    value = table["pairs"]
    toml.expect("report.pairs", value, isinstance(value, list), "a list of [agent, baseline]")
    pairs: list[tuple[str, str]] = []
    for i, pair in enumerate(value):
        key = f"report.pairs[{i}]"
        ok = isinstance(pair, list) and len(pair) == 2 and all(isinstance(a, str) for a in pair)
        toml.expect(key, pair, ok, "a pair of agent names, [agent, baseline]")
        for agent in pair:
            if agent not in names and agent not in AGENTS:
                toml.fail(
                    key,
                    f"{agent!r} is neither an agent of grid.agents ({', '.join(names)}) nor a "
                    f"known one ({', '.join(AGENTS)})",
                )
        if pair[0] == pair[1]:
            toml.fail(key, f"compares {pair[0]!r} with itself")
        if tuple(pair) in pairs:
            toml.fail(key, f"names the pair {pair} twice")
        pairs.append((pair[0], pair[1]))
    return tuple(pairs)


def _task(toml: TomlFile, name: str, spec: Any, common: dict[str, Any]) -> GridTask:
    where = f"tasks.{name}"
    spec = toml.table(where, spec)
    toml.keys(where, spec, TASK_KEYS, {"domain": "", "task": "", "steps": ""})
    domain, task = spec["domain"], spec["task"]
    toml.expect(f"{where}.domain", domain, isinstance(domain, str), "a string")
    toml.expect(f"{where}.task", task, isinstance(task, str) or is_int(task), "a string")
    if is_domain_path(domain):  # a domain file beside the grid file is found from anywhere
        domain = str((toml.path.parent / Path(domain).expanduser()).resolve())
    try:
        declaration = load_declaration(domain)
    except (ValueError, FileNotFoundError) as e:
        toml.fail(f"{where}.domain", str(e))
    try:
        preset = declaration.task(task)
    except ValueError as e:
        toml.fail(f"{where}.task", str(e))
    steps = toml.count(f"{where}.steps", spec["steps"])
    source = spec.get("from")
    toml.expect(f"{where}.from", source, source is None or isinstance(source, str), "a task name")
    texts = {}
    for key, default in (("figure", declaration.name), ("panel", name), ("why", "")):
        value = spec.get(key, default)
        toml.expect(f"{where}.{key}", value, isinstance(value, str), "a string")
        texts[key] = value
    zero_shot = None
    if "zero_shot" in spec:
        zero_shot = _zero_shot(toml, f"{where}.zero_shot", spec["zero_shot"], declaration)
    flags = {**common, **_train_flags(toml, f"{where}.train", spec.get("train", {}))}
    return GridTask(
        name, domain, preset.task, steps, source, texts["figure"], texts["panel"],
        texts["why"], flags, zero_shot,
    )  # fmt: skip


def _zero_shot(toml: TomlFile, where: str, spec: Any, declaration: Declaration) -> ZeroShot:
    spec = toml.table(where, spec)
    parameter = declaration.size
    if parameter is None:
        toml.fail(
            where,
            f"only tasks whose environment declares a size parameter have one ([env] size in "
            f"{declaration.file})",
        )
    toml.keys(where, spec, (parameter, "episodes"))
    sizes = spec.get(parameter, [])
    toml.expect(
        f"{where}.{parameter}",
        sizes,
        isinstance(sizes, list) and bool(sizes) and all(is_int(n) for n in sizes),
        "a list of counts >= 1",
    )
    for n in sizes:  # as the evaluation will ask for them: in 1 .. MAX_OBJECTS
        try:
            declaration.resized(Resize(int(n), parameter))
        except ValueError as e:
            toml.fail(f"{where}.{parameter}", str(e))
    episodes = toml.count(f"{where}.episodes", spec.get("episodes", 100), "a count")
    return ZeroShot(parameter, tuple(int(n) for n in sizes), episodes)


def _config(toml: TomlFile, task: GridTask, agent: GridAgent, seed: int) -> TrainConfig:
    flags = {**task.train, **agent.train}
    try:
        config = TrainConfig.for_domain(
            task.domain, task=task.task, agent=agent.agent, seed=seed, steps=task.steps, **flags
        )
        if config.run.agent in SB3_AGENTS and config.agent.sb3:
            from hdreprel.agents.sb3 import sb3_keywords  # SB3 is imported for its grids only

            sb3_keywords(config)  # each key one SB3's class takes, each value of its type
        return config
    except ConfigError as e:  # named in the variant's or the task's table where it is written
        if e.field in agent.train:
            toml.fail(f"agents.{agent.name}.{e.field}", f"on task {task.name}: {e}")
        key = f"tasks.{task.name}" + (f".train.{e.field}" if e.field in task.train else "")
        toml.fail(key, str(e))
    except ValueError as e:
        toml.fail(f"tasks.{task.name}", str(e))


def _one_module_each(toml: TomlFile, tasks: list[GridTask]) -> None:
    """Refuse two tasks whose domains are declared in different files but name environment
    modules of one name from different folders (two copies of one scaffold, ``mine_env``
    beside ``a/mine.toml`` and ``b/mine.toml``): a process imports a module once, by its
    name, so the second domain's runs and checks would step the first one's environment."""
    first: dict[str, tuple[GridTask, Declaration]] = {}
    for task in tasks:
        declaration = load_declaration(task.domain)
        module = declaration.entry_point.split(":")[0].split(".")[0]
        if module not in first:
            first[module] = task, declaration
            continue
        other, seen = first[module]
        if seen.file == declaration.file or seen.python_path == declaration.python_path:
            continue  # one declaration, or the very same module found in the same folders
        toml.fail(
            f"tasks.{task.name}.domain",
            f"its environment module {module!r} ({declaration.file}) has the name of task "
            f"{other.name}'s, from another folder: a process imports one module of a name, "
            "so it would step the other's environment; rename one (env.entry_point)",
        )


def _train_flags(toml: TomlFile, where: str, table: Any) -> dict[str, Any]:
    """A ``train`` table checked against TrainConfig's fields: known names, right types."""
    table = toml.table(where, table)
    for key in table:
        if key.replace("-", "_") in SET_BY_GRID:
            toml.fail(
                f"{where}.{key}", "is set by the grid itself (tasks, grid.agents, grid.seeds)"
            )
    try:
        return table_flags(table)
    except FlagError as e:
        toml.fail(f"{where}.{e.key}", e.message)


def _sources_first(
    toml: TomlFile, tasks: list[GridTask], by_name: dict[str, GridTask]
) -> list[GridTask]:
    """The tasks in file order, except that a task comes after the task it starts from."""
    ordered: list[GridTask] = []
    placing: set[str] = set()

    def place(task: GridTask) -> None:
        if task in ordered:
            return
        if task.name in placing:
            toml.fail(f"tasks.{task.name}.from", "the +T sources form a cycle")
        placing.add(task.name)
        if task.source is not None:
            place(by_name[task.source])
        ordered.append(task)

    for task in tasks:
        place(task)
    return ordered


def _folder_name(toml: TomlFile, key: str, name: Any, what: str) -> None:
    """``name`` names a folder below the grid's run and results folders (a task's, or the
    grid's own by default), so it must be one plain path component: no ``/``, no ``..``."""
    if not isinstance(name, str) or not _FOLDER_NAME.fullmatch(name) or set(name) == {"."}:
        toml.fail(
            key,
            f"{name!r} cannot name {what}: it names a folder below --out and --results, so "
            "letters, digits and . _ + - only, starting with a letter or digit",
        )


def _string_list(toml: TomlFile, key: str, value: Any) -> list[str]:
    ok = isinstance(value, list) and bool(value) and all(isinstance(v, str) for v in value)
    toml.expect(key, value, ok, "a non-empty list of names")
    names: list[str] = value
    return names
