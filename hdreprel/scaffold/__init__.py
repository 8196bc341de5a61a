"""``hdreprel new-domain``: a small, complete, working domain of your own, to edit into yours.

:func:`write_domain` writes three files into a folder, all or none, from the templates beside
this module (``templates/*.tmpl``, :class:`string.Template` text with ``$name`` and
``$Camel``), once the domain file they make has loaded:

- ``NAME.pl``: the knowledge (tasks, methods, options, D-FOCI statements, the vector);
- ``NAME.toml``: its declaration (``entry_point = "NAME_env:CamelEnv"``, ``python_path =
  "."``, two tasks, a training preset);
- ``NAME_env.py``: the environment, a :class:`hdreprel.envs.GridEnv`.

The domain: a 7x7 grid of two rooms, a key and a gem; tasks ``fetch_key`` and
``fetch_both``; options ``go_to(X)`` and ``pick(X)``; the agent's cell latent. It plans,
abstracts and learns as written (docs/domains.md, "Starting from the scaffold").
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import tempfile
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
NAME_BYTES = 255
"""The longest file name most file systems allow, in bytes (a name's letters are one each)."""
LONGEST_SUFFIX = "-fetch_both"
"""The longest ending of a file or folder named after the domain: its run folder
``runs/NAME-fetch_both`` (next_steps); ``NAME-grid.toml`` and ``NAME_env.py`` are shorter."""
MAX_NAME = NAME_BYTES - len(LONGEST_SUFFIX)
"""The longest domain name: every file named after it still fits a file name."""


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
    Prolog atom and Python identifier, short enough for every file named after it, no bundled
    domain's, no Prolog module's. (Whether the domain it makes loads is :func:`write_domain`'s
    last check: the loader's.)"""
    if not _NAME.fullmatch(name):
        raise ScaffoldError(
            f"domain name {name!r}: must be a lowercase letter then lowercase letters, digits "
            "or _ ([a-z][a-z0-9_]*): a Prolog atom and a Python identifier"
        )
    if len(name) > MAX_NAME:
        raise ScaffoldError(
            f"domain name {name[:20]!r}... ({len(name)} characters): at most {MAX_NAME}, so "
            f"that every file named after it (the longest: its run folder NAME{LONGEST_SUFFIX}) "
            f"fits in a file name's {NAME_BYTES} bytes"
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
    files written: all three or, where a ScaffoldError says why not, none (and no folder made).

    It refuses a bad name, a folder that is a file, and any of the three files there already
    before writing anything; then it writes them into a hidden folder inside ``folder``, loads
    the domain file from there (a name the loader refuses, such as a library module's, is
    refused with its reason), and moves them into place. A file-system error (a read-only or
    full disk, a name too long for it) is a ScaffoldError naming the path and the system's
    reason. The load leaves the module loaded (a handle to another file of that module
    refuses to answer after it, as after any load)."""
    check_name(name)
    scaffold = Scaffold(name, folder)
    _check_folder(folder)
    for path in scaffold.files.values():
        _check_free(path)
    texts = {path: scaffold.text(template) for template, path in scaffold.files.items()}
    made = _missing_folders(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _write_through(name, folder, texts)
    except (OSError, ScaffoldError) as error:
        for path in made:  # the innermost first: only the folders this call made
            with contextlib.suppress(OSError):
                path.rmdir()
        if isinstance(error, ScaffoldError):
            raise
        raise ScaffoldError(f"{_unwritten(error, folder)}; nothing was written") from error
    return list(texts)


def _check_folder(folder: Path) -> None:
    """A ScaffoldError unless ``folder`` is a folder or can be made one: no file in the way."""
    for path in (folder, *folder.parents):
        if path.exists():
            if not path.is_dir():
                why = "not a folder" if path == folder else f"{path} is a file, not a folder"
                raise ScaffoldError(f"--dir {folder}: {why}")
            return


def _check_free(path: Path) -> None:
    """A ScaffoldError where ``path`` is there already (a file, a folder or a link)."""
    if path.exists() or path.is_symlink():
        raise ScaffoldError(f"{path} exists already; move it away or choose another name")


def _missing_folders(folder: Path) -> list[Path]:
    """The folders that making ``folder`` would make, the innermost first."""
    missing = []
    for path in (folder, *folder.parents):
        if path.exists():
            break
        missing.append(path)
    return missing


def _write_through(name: str, folder: Path, texts: dict[Path, str]) -> None:
    """Write ``texts`` into a hidden folder of ``folder``, check that the domain file loads,
    and move each file into place, the moved ones moved back if one cannot be."""
    staging = Path(tempfile.mkdtemp(prefix=".new-domain-", dir=folder))
    try:
        for path, text in texts.items():
            _write_staged(staging / path.name, path, text)
        _check_loads(name, staging / f"{name}.pl")
        moved: list[Path] = []
        try:
            for path in texts:
                _check_free(path)  # again: made since write_domain looked?
                os.rename(staging / path.name, path)
                moved.append(path)
        except (OSError, ScaffoldError):
            for path in moved:
                with contextlib.suppress(OSError):
                    os.rename(path, staging / path.name)
            raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _write_staged(staged: Path, path: Path, text: str) -> None:
    """Write ``text`` to ``staged``; an OSError then names ``path``, the file it is for."""
    try:
        staged.write_text(text)
    except OSError as error:
        raise type(error)(error.errno, error.strerror, str(path)) from error


def _unwritten(error: OSError, folder: Path) -> str:
    """An OSError of :func:`write_domain` as the start of its one line: the path (the folder,
    where the error names a path of its hidden one) and the system's reason."""
    where = Path(error.filename) if error.filename else folder
    if where.name.startswith(".new-domain-") or where.parent.name.startswith(".new-domain-"):
        where = folder
    return f"cannot write {where}: {error.strerror or error}"


def _check_loads(name: str, domain_file: Path) -> None:
    """A ScaffoldError naming ``name`` where the loader refuses the domain file it made (a
    module name the loader takes for a library's, such as ``yall``), with the loader's first
    reason."""
    from hdreprel.knowledge import DomainLoadError, load_domain

    try:
        load_domain(domain_file)
    except DomainLoadError as error:
        reason = error.problems[0].message if error.problems else str(error)
        raise ScaffoldError(
            f"domain name {name!r}: the domain it makes does not load ({reason})"
        ) from error


def next_steps(name: str, folder: Path) -> str:
    """What to try after :func:`write_domain`, as ``hdreprel new-domain`` prints it."""
    pl = shlex.quote(str(folder / f"{name}.pl"))
    grid = shlex.quote(str(folder / f"{name}-grid.toml"))
    task = TASKS[0]
    return f"""\
next (from any folder; no PYTHONPATH needed):
  hdreprel check {pl}
  hdreprel plan {pl} --task {TASKS[1]} --seed 0 --trust-domain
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
