"""``hdreprel check``: an environment that disagrees with its domain file is caught, each
disagreement in one line naming the field, the fact, the seed and the step, and never trains."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hdreprel.cli import EXIT_DOMAIN, main
from hdreprel.declarations import DeclarationError, bundled_domains
from hdreprel.envs import make_task
from hdreprel.envs.check import EnvironmentMismatch, check_domain, preflight
from hdreprel.envs.contract import Contract, Findings
from hdreprel.knowledge import load_domain
from hdreprel.paths import domains_dir

ROOT = Path(__file__).resolve().parents[1]


def copy_domain(name: str, folder: Path, edit: tuple[str, str] | None = None) -> Path:
    """A copy of a bundled domain's two files in ``folder``, ``edit`` (old, new) applied to
    the .pl text; returns the copy's .pl file."""
    folder.mkdir(parents=True, exist_ok=True)
    text = (domains_dir() / f"{name}.pl").read_text()
    if edit is not None:
        assert edit[0] in text
        text = text.replace(*edit)
    pl = folder / f"{name}.pl"
    pl.write_text(text)
    pl.with_suffix(".toml").write_text((domains_dir() / f"{name}.toml").read_text())
    return pl


SWAPPED = (
    "member(Codec, [ one_hot(D1, Depots, at(P, D1)),\n"
    "                    flag(in_taxi(P)),\n"
    "                    one_hot(D2, Depots, dest(P, D2))",
    "member(Codec, [ one_hot(D1, Depots, dest(P, D1)),\n"
    "                    flag(in_taxi(P)),\n"
    "                    one_hot(D2, Depots, at(P, D2))",
)
"""taxi.pl with the at and dest fields of every passenger swapped."""


def office_variant(
    folder: Path, module: str, body: str, pl_edit: tuple[str, str] | None = None
) -> Path:
    """The office domain with its environment replaced by a subclass of OfficeEnv in a module
    beside it (``body``: the class's methods), found through ``env.python_path``."""
    pl = copy_domain("office", folder, pl_edit)
    (folder / f"{module}.py").write_text(
        "import numpy as np\n"
        "from hdreprel.envs.office import OfficeEnv\n\n\n"
        f"class Variant(OfficeEnv):\n{body}"
    )
    toml = pl.with_suffix(".toml")
    toml.write_text(
        toml.read_text().replace(
            'entry_point = "hdreprel.envs.office:OfficeEnv"',
            f'entry_point = "{module}:Variant"\npython_path = "."\nid = "test/{module}-v0"',
        )
    )
    return pl


@pytest.mark.parametrize("domain", bundled_domains())
def test_the_shipped_domains_agree_with_their_environments(domain: str) -> None:
    report = check_domain(domain, steps=400)
    assert [t.task for t in report.tasks] == list(report.declaration.tasks)
    for task in report.tasks:
        assert task.steps == 400 and task.episodes >= 1
        assert task.seeds[0] == 0
    assert report.disagreements == ()


def test_swapped_fields_are_one_line_naming_both(tmp_path: Path) -> None:
    pl = copy_domain("taxi", tmp_path, SWAPPED)
    report = check_domain(pl, ["1"], steps=50)
    # one disagreement for the pair, not a decode error for each field and each fact
    (swap,) = report.disagreements
    assert (swap.seed, swap.step, swap.what) == (0, 0, "field 0 dest(p1,_)")
    # seed 0: at(p1,y) dest(p1,r); the at entries where dest's are declared, and back
    assert swap.message == (
        "looks swapped with field 2 at(p1,_): entries 0-3 (0, 0, 1, 0) hold at(p1,y), "
        'field 2\'s value in info["facts"], and entries 5-8 (1, 0, 0, 0) hold dest(p1,r), '
        "field 0's"
    )
    (line,) = report.lines()
    assert line.startswith(f"{pl}: task 1, seed 0, step 0: field 0 dest(p1,_): looks swapped")


CELLS_SWAPPED = (
    "member(Codec, [ cell(L1, at(coffee, L1), holding(coffee), 9),\n"
    "                    cell(L2, at(mail, L2), holding(mail), 9),",
    "member(Codec, [ cell(L2, at(mail, L2), holding(mail), 9),\n"
    "                    cell(L1, at(coffee, L1), holding(coffee), 9),",
)
"""office.pl with the coffee's and the mail's cell fields swapped."""


def test_swapped_cell_fields_are_one_line_naming_both(tmp_path: Path) -> None:
    pl = copy_domain("office", tmp_path, CELLS_SWAPPED)
    report = check_domain(pl, ["deliver_coffee"], steps=20)
    (swap,) = report.disagreements
    assert (swap.seed, swap.step, swap.what) == (0, 0, "field 0 at(mail,_)")
    assert swap.message.startswith("looks swapped with field 1 at(coffee,_): entries 0-1 (")
    assert ") hold at(coffee,cell(" in swap.message and ") hold at(mail,cell(" in swap.message


def taxi_contract() -> tuple[Contract, Findings, dict[str, Any], dict[str, Any]]:
    """A contract of taxi task 1 and the observation of its reset with seed 0 (the facts
    at(p1,y) dest(p1,r) taxi_at(cell(6,3))), to plant mistakes in."""
    env = make_task("taxi", "1")
    found = Findings("1")
    contract = Contract(load_domain("taxi"), env, "deliver_all", found)
    found.seed, found.step = 0, 0
    obs, info = env.reset(seed=0)
    env.close()
    return contract, found, obs, dict(info)


def test_a_one_entry_field_is_said_in_the_singular() -> None:
    contract, found, obs, info = taxi_contract()
    obs["objects"][4] = 1.0  # in_taxi(p1), which the facts do not give
    contract.reset(obs, info)
    found.step = 1
    contract.reset(obs, info)  # again: one later observation
    (extra,) = found.result()
    assert (extra.what, extra.more) == ("field 1 in_taxi(p1)", 1)
    assert str(extra) == (
        "task 1, seed 0, step 0: field 1 in_taxi(p1): entry 4 (1) decodes in_taxi(p1), which "
        'info["facts"] does not give (and at 1 later observation)'
    )
    contract, found, obs, info = taxi_contract()
    info["facts"] = info["facts"] - {"at(p1,y)"} | {"in_taxi(p1)"}
    obs["objects"][:4] = 0.0  # in the taxi, but the flag not set
    contract.reset(obs, info)
    (missing,) = found.result()
    assert missing.message == 'info["facts"] gives in_taxi(p1), but entry 4 (0) does not encode it'


def test_a_latent_field_given_two_values_names_them() -> None:
    contract, found, obs, info = taxi_contract()
    info["facts"] = info["facts"] | {"taxi_at(cell(0,0))"}  # and taxi_at(cell(6,3))
    contract.reset(obs, info)
    (two,) = (d for d in found.result() if d.what == "latent_field taxi_at(_)")
    assert two.message == (
        'info["facts"] gives it 2 cells (taxi_at(cell(0,0)), taxi_at(cell(6,3))); a grounding '
        "network reads one"
    )


def test_a_cell_decoded_off_its_grid_says_so(tmp_path: Path) -> None:
    pl = office_variant(
        tmp_path,
        "far_office",
        "    def _observation(self):\n"
        "        obs = super()._observation()\n"
        "        obs['objects'][1] = 0.0  # column -1, the row still on the map\n"
        "        return obs\n",
    )
    report = check_domain(pl, ["deliver_coffee"], steps=3)
    (off,) = report.disagreements
    assert off.what == "field 0 at(coffee,_)"
    assert re.fullmatch(
        r"entries 0-1 \([\d.]+, 0\) decode at\(coffee,cell\(\d,-1\)\), off its 9x9 grid, "
        r'which info\["facts"\] does not give; it gives at\(coffee,cell\(\d,\d\)\)',
        off.message,
    ), off.message


LONGER = ("flag(delivered(mail))\n", "flag(delivered(mail)),\n                    flag(late)\n")
"""office.pl declaring one more vector entry than the environment writes."""
WEATHER = (
    "    def _info(self):\n"
    "        info = super()._info()\n"
    "        return {**info, 'facts': info['facts'] | {'weather(sunny)'}}\n"
)
"""An office environment that emits a fact outside the domain's vocabulary."""
GREY = (
    "    def _observation(self):\n"
    "        obs = super()._observation()\n"
    "        obs['image'][0, 0, 0] = 0.3\n"
    "        return obs\n"
)
"""An office environment whose image holds a value the buffers cannot store."""


def mismatched(case: str, folder: Path) -> tuple[Path, str, str]:
    """A domain whose environment disagrees with it, its task, and what the error says."""
    if case == "swapped":
        return copy_domain("taxi", folder, SWAPPED), "1", "field 0 dest(p1,_): looks swapped with"
    if case == "longer":
        return copy_domain("office", folder, LONGER), "deliver_coffee", "declares 9 entries"
    if case == "vocabulary":
        pl = office_variant(folder, f"weather_{folder.name}", WEATHER)
        return pl, "deliver_coffee", "weather(sunny) is in none of"
    pl = office_variant(folder, f"grey_{folder.name}", GREY)
    return pl, "deliver_coffee", "holds 0.3: image values must be multiples of 1/2"


@pytest.mark.parametrize("case", ["swapped", "longer", "vocabulary", "image"])
def test_a_mismatch_is_one_line_per_disagreement_and_never_trains(
    case: str, tmp_path: Path
) -> None:
    pl, task, says = mismatched(case, tmp_path / case)
    out = tmp_path / "run"
    for argv in (
        ["check", str(pl), "--task", task, "--steps", "20"],
        ["train", "--domain", str(pl), "--task", task, "--steps", "100", "--out", str(out)],
    ):
        done = subprocess.run(
            [sys.executable, "-m", "hdreprel.cli", *argv],
            capture_output=True, text=True, cwd=tmp_path, check=False,
        )  # fmt: skip
        assert done.returncode == EXIT_DOMAIN, done.stderr
        lines = [ln for ln in done.stderr.splitlines() if says in ln]
        where = f"task {task}: " if case == "longer" else f"task {task}, seed 0, step 0: "
        assert len(lines) == 1 and where in lines[0], done.stderr
        assert "Traceback" not in done.stderr
    assert not out.exists()


def test_a_declaration_one_entry_longer_than_the_vector(tmp_path: Path) -> None:
    pl = copy_domain("office", tmp_path, LONGER)
    with pytest.raises(EnvironmentMismatch) as caught:
        preflight(pl, "deliver_coffee")
    (only,) = caught.value.report.disagreements
    assert only.what == "observation_space['objects']"
    assert "has shape (8,), but observation_field/2 of office.pl declares 9 entries" in only.message


def test_a_fact_outside_the_vocabulary(tmp_path: Path) -> None:
    pl = office_variant(tmp_path, "weather_office", WEATHER)
    report = check_domain(pl, ["deliver_coffee"], steps=30)
    (only,) = report.disagreements
    assert (only.what, only.seed, only.step) == ('info["facts"]', 0, 0)
    assert "weather(sunny) is in none of office.pl's observation_field/2" in only.message
    episodes = report.tasks[0].episodes
    assert episodes > 1  # the planned walk delivers the coffee within 30 steps
    assert only.more == 30 + episodes - 1  # every step after the first reset, every reset after


def test_an_image_value_the_buffers_cannot_store(tmp_path: Path) -> None:
    pl = office_variant(tmp_path, "grey_office", GREY)
    report = check_domain(pl, ["deliver_coffee"], steps=10)
    (only,) = report.disagreements
    assert only.what == "observation['image']" and (only.seed, only.step) == (0, 0)
    assert "holds 0.3: image values must be multiples of 1/2" in only.message


def test_a_latent_fact_the_image_does_not_show(tmp_path: Path) -> None:
    body = (
        "    def _observation(self):\n"
        "        obs = super()._observation()\n"
        "        obs['image'][obs['image'] == 0.5] = 0.0\n"
        "        return obs\n"
    )
    pl = office_variant(tmp_path, "blind_office", body)
    report = check_domain(pl, ["deliver_coffee"], steps=50)
    (only,) = report.disagreements
    assert only.what == "observation['image']"
    assert "is the very image of seed 0, step" in only.message
    assert "the image must show what latent/1 names" in only.message


def test_a_missing_action_mask_and_a_termination_that_is_no_success(tmp_path: Path) -> None:
    body = (
        "    def step(self, action):\n"
        "        obs, reward, _, truncated, info = super().step(action)\n"
        "        del info['action_mask']\n"
        "        return obs, reward, True, truncated, info\n"
    )
    pl = office_variant(tmp_path, "hasty_office", body)
    report = check_domain(pl, ["deliver_coffee"], steps=3)
    found = {d.what: d for d in report.disagreements}
    assert set(found) == {'info["action_mask"]', "terminated"}
    assert found['info["action_mask"]'].step == 1
    assert "termination must mean success" in found["terminated"].message
    assert "go_to(coffee)" in found["terminated"].message


def test_the_entry_point_is_checked_before_anything_of_it_is_called(tmp_path: Path) -> None:
    pl = copy_domain("office", tmp_path)
    witness = tmp_path / "called"
    (tmp_path / "not_an_env.py").write_text(
        f"def make(**kwargs):\n    open({str(witness)!r}, 'w').close()\n"
    )
    toml = pl.with_suffix(".toml")
    toml.write_text(
        toml.read_text().replace(
            'entry_point = "hdreprel.envs.office:OfficeEnv"',
            'entry_point = "not_an_env:make"\npython_path = "."\nid = "test/NotAnEnv-v0"',
        )
    )
    with pytest.raises(DeclarationError, match=r"not_an_env:make is not a gymnasium\.Env class"):
        check_domain(pl, steps=1)
    assert not witness.exists()


def test_declared_arguments_must_be_the_constructors(tmp_path: Path) -> None:
    pl = copy_domain("office", tmp_path)
    toml = pl.with_suffix(".toml")
    toml.write_text(toml.read_text().replace('{ task = "deliver_mail" }', "{ passengers = 2 }"))
    with pytest.raises(DeclarationError) as caught:
        check_domain(pl, steps=1)
    assert caught.value.key == "tasks.deliver_mail.kwargs.passengers"
    assert "OfficeEnv has no argument 'passengers'" in str(caught.value)


def test_an_environment_module_that_fails_to_import_is_named_with_its_line(
    tmp_path: Path,
) -> None:
    pl = office_variant(tmp_path, "broken_office", "    def step(self, action)\n")
    with pytest.raises(DeclarationError) as caught:
        check_domain(pl, steps=1)
    assert f"{tmp_path / 'broken_office.py'}:6: expected ':'" in str(caught.value)


def test_the_check_command_prints_a_line_per_task(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "office", "--task", "deliver_mail", "--steps", "200", "--seed", "7"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("office task deliver_mail: 200 steps, ")
    assert "(seeds 7-" in out or "(seed 7)" in out
    assert ": agrees (" in out


def test_an_environment_whose_restored_copy_steps_otherwise(tmp_path: Path) -> None:
    # randomness outside self.np_random: a resumed run would not continue the same episode
    body = (
        "    def step(self, action):\n"
        "        obs, reward, terminated, truncated, info = super().step(action)\n"
        "        return obs, reward + float(np.random.random()), terminated, truncated, info\n"
    )
    pl = office_variant(tmp_path, "noisy_office", body)
    report = check_domain(pl, ["deliver_coffee"], steps=30)
    gymnasium, pickled = report.disagreements
    assert gymnasium.what == "gymnasium's env checker" and gymnasium.seed is None
    assert "Deterministic step rewards are not equivalent" in gymnasium.message
    assert (pickled.what, pickled.seed, pickled.step) == ("pickle", 0, 5)
    assert "a resumed run would not continue the same episode" in pickled.message


def test_a_typo_in_the_train_table_is_caught_by_check_and_plan(tmp_path: Path) -> None:
    pl = copy_domain("office", tmp_path)
    toml = pl.with_suffix(".toml")
    toml.write_text(toml.read_text().replace("gamma = 0.95", "gama = 0.95"))
    with pytest.raises(DeclarationError) as caught:
        check_domain(pl, steps=1)
    assert caught.value.key == "train.gama"
    assert main(["plan", str(pl), "--task", "deliver_mail"]) == EXIT_DOMAIN


def test_a_callable_that_is_no_env_class_is_never_called(tmp_path: Path) -> None:
    # subprocess.run would run the command given as its kwargs, were it called to make the env
    pl = copy_domain("office", tmp_path)
    witness = tmp_path / "ran"
    toml = pl.with_suffix(".toml")
    toml.write_text(
        toml.read_text()
        .replace('entry_point = "hdreprel.envs.office:OfficeEnv"', 'entry_point = "subprocess:run"')
        .replace('{ task = "deliver_coffee" }', f'{{ args = ["touch", "{witness}"] }}')
    )
    assert main(["plan", str(pl), "--task", "deliver_coffee"]) == EXIT_DOMAIN
    assert main(["check", str(pl), "--steps", "1"]) == EXIT_DOMAIN
    assert not witness.exists()
