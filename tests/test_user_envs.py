"""A domain of the user's own: its environment code found through ``env.python_path`` from
any folder, and shipped to a grid's Ray workers."""

from __future__ import annotations

from pathlib import Path

import pytest

from hdreprel.declarations import DeclarationError, load_declaration
from hdreprel.envs import make_task
from hdreprel.grids.experiment import runtime_env
from hdreprel.grids.grid import load_grid
from hdreprel.paths import domains_dir


def office_elsewhere(folder: Path, env_lines: str = "") -> Path:
    """The office domain in ``folder``, its environment a subclass in ``code/tidy_office.py``
    (with a helper module and a package beside it), declared with ``python_path``."""
    folder.mkdir(parents=True)
    pl = folder / "tidy.pl"
    pl.write_text((domains_dir() / "office.pl").read_text())
    code = folder / "code"
    (code / "helpers").mkdir(parents=True)
    (code / "helpers" / "__init__.py").write_text("STEP_COST = 1.0\n")
    (code / "notes").mkdir()  # a folder that is no package: not shipped
    (code / "tidy_office.py").write_text(
        "from helpers import STEP_COST\n"
        "from hdreprel.envs.office import OfficeEnv\n\n\n"
        "class TidyOfficeEnv(OfficeEnv):\n"
        "    def __init__(self, task='deliver_coffee', render_mode=None):\n"
        "        super().__init__(task, render_mode, step_cost=STEP_COST)\n"
    )
    toml = (domains_dir() / "office.toml").read_text()
    toml = toml.replace(
        'entry_point = "hdreprel.envs.office:OfficeEnv"',
        'entry_point = "tidy_office:TidyOfficeEnv"\npython_path = "code"' + env_lines,
    )
    pl.with_suffix(".toml").write_text(toml)
    return pl


def test_python_path_is_resolved_beside_the_declaration(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pl = office_elsewhere(tmp_path / "mine")
    monkeypatch.chdir(tmp_path)  # not the domain's folder: only python_path finds the code
    declaration = load_declaration(pl)
    assert declaration.python_path == ((tmp_path / "mine" / "code").resolve(),)
    assert declaration.env_id == "tidy_office/TidyOffice-v0"
    env = make_task(pl, "deliver_mail")
    assert type(env.unwrapped).__name__ == "TidyOfficeEnv"
    env.close()


def test_bundled_declarations_have_no_python_path() -> None:
    assert load_declaration("taxi").python_path == ()


@pytest.mark.parametrize(
    ("value", "says"),
    [
        ('"nowhere"', "'nowhere' is no folder"),
        ("3", "expected a folder or a list of folders, not 3"),
        ('["code", 4]', "expected a folder or a list of folders"),
    ],
)
def test_a_bad_python_path_names_the_key(tmp_path: Path, value: str, says: str) -> None:
    pl = office_elsewhere(tmp_path / "mine")
    toml = pl.with_suffix(".toml")
    toml.write_text(toml.read_text().replace('python_path = "code"', f"python_path = {value}"))
    with pytest.raises(DeclarationError) as caught:
        load_declaration(pl)
    assert caught.value.key == "env.python_path" and says in str(caught.value)


def test_a_module_not_on_the_python_path_says_where_it_looked(tmp_path: Path) -> None:
    pl = office_elsewhere(tmp_path / "mine")
    toml = pl.with_suffix(".toml")
    toml.write_text(toml.read_text().replace("tidy_office:", "untidy_office:"))
    with pytest.raises(DeclarationError, match="No module named 'untidy_office'") as caught:
        make_task(pl, "deliver_coffee")
    assert f"env.python_path names the folders that hold it; now: {tmp_path}" in str(caught.value)


def test_a_grid_ships_the_code_of_its_user_domains_to_ray(tmp_path: Path) -> None:
    pl = office_elsewhere(tmp_path / "mine")
    grid_file = tmp_path / "grid.toml"
    grid_file.write_text(
        "[grid]\nagents = ['hdreprel']\nseeds = [0, 1]\n\n"
        f"[tasks.tidy]\ndomain = '{pl}'\ntask = 'deliver_coffee'\nsteps = 1000\nwhy = 'a test'\n"
        "[tasks.taxi-1]\ndomain = 'taxi'\ntask = '1'\nsteps = 1000\nwhy = 'a test'\n"
    )
    runs = load_grid(grid_file).runs
    code = (tmp_path / "mine" / "code").resolve()
    # every module and package of the python_path folder, once; nothing for taxi
    assert runtime_env(runs) == {
        "py_modules": [str(code / "helpers"), str(code / "tidy_office.py")]
    }
    assert runtime_env([r for r in runs if r.task.name == "taxi-1"]) is None
