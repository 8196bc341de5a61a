"""``hdreprel new-domain``: a small, complete, working domain of your own, to edit into yours.

:func:`write_domain` writes three files into a folder, from the templates beside this module
(``templates/*.tmpl``, :class:`string.Template` text with ``$name`` and ``$Camel``):

- ``NAME.pl``: the knowledge (tasks, methods, options, D-FOCI statements, the vector);
- ``NAME.toml``: its declaration (``entry_point = "NAME_env:CamelEnv"``, ``python_path =
  "."``, two tasks, a training preset);
- ``NAME_env.py``: the environment, a :class:`hdreprel.envs.GridEnv`.

The domain: a 7x7 grid of two rooms, a key and a gem; tasks ``fetch_key`` and
``fetch_both``; options ``go_to(X)`` and ``pick(X)``; the agent's cell latent. It plans,
abstracts and learns as written (docs/domains.md, "Starting from the scaffold").
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path
from string import Template

from hdreprel.declarations import bundled_domains

TEMPLATES = Path(__file__).resolve().parent / "templates"
_NAME = re.compile(r"[a-z][a-z0-9_]*")
ENGINE_MODULES = (
    "bridge", "dfoci", "domain", "hdreprel", "htn", "lint", "observation", "source", "state",
)  # fmt: skip
"""The Prolog modules of prolog/: a domain's module may not take their names."""
PROLOG_MODULES = (
    "apply", "apply_macros", "assoc", "error", "lists", "occurs", "option", "ordsets", "pairs",
    "predicate_options", "prolog_codewalk", "prolog_debug", "prolog_format", "record",
    "sandbox", "shlib", "swi_option", "system", "terms", "time", "user",
)  # fmt: skip
"""SWI-Prolog modules loaded beside the engine (SWI-Prolog 9): loading refuses a domain
module of one of these names, so the scaffold refuses it first."""
TASKS = ("fetch_key", "fetch_both")
"""The scaffold domain's tasks, as its declaration names them."""


class ScaffoldError(ValueError):
    """A domain the scaffold will not write: a bad name, or a file already there (one line)."""


@dataclass(frozen=True)
class Scaffold:
    """The files of a domain called ``name`` in ``folder``, before they are written."""

    name: str
    folder: Path

    @property
    def camel(self) -> str:
        """The environment class's name less ``Env``: ``my_world`` -> ``MyWorld``."""
        return "".join(part.capitalize() for part in self.name.split("_"))

    @property
    def files(self) -> dict[str, Path]:
        """Each template's name and the file it becomes."""
        return {
            "domain.pl.tmpl": self.folder / f"{self.name}.pl",
            "domain.toml.tmpl": self.folder / f"{self.name}.toml",
            "env.py.tmpl": self.folder / f"{self.name}_env.py",
        }

    def text(self, template: str) -> str:
        """A template filled in for this domain."""
        source = Template((TEMPLATES / template).read_text())
        return source.substitute(name=self.name, Camel=self.camel)


def check_name(name: str) -> None:
    """Raise a ScaffoldError naming ``name`` unless it can name a new domain: a lowercase
    Prolog atom and Python identifier, no bundled domain's, no Prolog module's."""
    if not _NAME.fullmatch(name):
        raise ScaffoldError(
            f"domain name {name!r}: must be a lowercase letter then lowercase letters, digits "
            "or _ ([a-z][a-z0-9_]*): a Prolog atom and a Python identifier"
        )
    if name in bundled_domains():
        raise ScaffoldError(
            f"domain name {name!r} is a bundled domain's ({', '.join(bundled_domains())}); "
            "give yours another"
        )
    if name in ENGINE_MODULES or name in PROLOG_MODULES:
        raise ScaffoldError(
            f"domain name {name!r} is taken by a Prolog module of hdreprel or SWI-Prolog; "
            "give yours another"
        )


def write_domain(name: str, folder: Path) -> list[Path]:
    """Write the scaffold domain ``name`` into ``folder`` (made if missing) and return the
    files written. Nothing is written where a ScaffoldError says why not: a bad name, a
    folder that is a file, or any of the three files there already."""
    check_name(name)
    scaffold = Scaffold(name, folder)
    if folder.exists() and not folder.is_dir():
        raise ScaffoldError(f"--dir {folder}: not a folder")
    for path in scaffold.files.values():
        if path.exists() or path.is_symlink():
            raise ScaffoldError(f"{path} exists already; move it away or choose another name")
    texts = {path: scaffold.text(template) for template, path in scaffold.files.items()}
    folder.mkdir(parents=True, exist_ok=True)
    for path, text in texts.items():
        path.write_text(text)
    return list(texts)


def next_steps(name: str, folder: Path) -> str:
    """What to try after :func:`write_domain`, as ``hdreprel new-domain`` prints it."""
    pl = shlex.quote(str(folder / f"{name}.pl"))
    grid = shlex.quote(str(folder / f"{name}-grid.toml"))
    task = TASKS[0]
    return f"""\
next (from any folder; no PYTHONPATH needed):
  hdreprel check {pl}
  hdreprel plan {pl} --task {TASKS[1]} --seed 0
  hdreprel abstraction {pl} 'go_to(key)'
  hdreprel train --domain {pl} --task {task} --steps 20000 --eval-every 2000 \\
      --out runs/{name}-{task}
a one-run grid: write {grid} with these lines (the domain's path is relative to the grid)
  [grid]
  agents = ["hdreprel"]
  seeds = [0]
  [tasks.{task}]
  domain = "{name}.pl"
  task = "{task}"
  steps = 20000
and run it: hdreprel experiment {grid} --num-cpus 1
"""
