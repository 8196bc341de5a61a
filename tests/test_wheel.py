"""A built wheel carries the Prolog files and finds them without the checkout."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (path,) = out.glob("hdreprel-*.whl")
    return path


def test_wheel_contains_the_prolog_files_and_declarations(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for pl in (ROOT / "prolog").glob("*.pl"):
        assert f"hdreprel/_prolog/{pl.name}" in names
    for pl in (ROOT / "domains").glob("*.pl"):
        assert f"hdreprel/_domains/{pl.name}" in names
        assert f"hdreprel/_domains/{pl.stem}.toml" in names
    templates = sorted((ROOT / "hdreprel" / "scaffold" / "templates").glob("*.tmpl"))
    assert len(templates) == 3
    for template in templates:  # hdreprel new-domain's
        assert f"hdreprel/scaffold/templates/{template.name}" in names


def test_installed_wheel_plans(wheel: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = (
        "import hdreprel.paths as p, hdreprel.knowledge as hp;"
        f"assert str(p.prolog_dir()).startswith({str(site)!r}), p.prolog_dir();"
        "import hdreprel.declarations as hd;"
        "assert hd.load_declaration('taxi').task('2').kwargs['passengers'] == 2;"
        "d = hp.load_domain('taxi');"
        "print(d.file, [str(o) for o in d.plan(['at(p1,r)', 'dest(p1,g)'], 'deliver_all')]);"
        "import pathlib, hdreprel.scaffold as s;"
        "pl = s.write_domain('mine', pathlib.Path('mine'))[0];"
        "print([str(o) for o in hp.load_domain(pl).plan(['at(key,cell(1,1))', 'at(gem,cell(2,2))',"
        " 'agent_at(cell(0,0))'], 'fetch_key')])"
    )
    # run from an empty folder with the unpacked wheel first on the path: it, not the checkout's
    # editable install, provides hdreprel (the assert on prolog_dir checks that)
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    assert str(site) in done.stdout and "['pick(p1)', 'drop(p1)']" in done.stdout
    assert "['go_to(key)', 'pick(key)']" in done.stdout  # new-domain's templates, from the wheel
