"""``hdreprel check``: an environment that disagrees with its domain file is caught, each
disagreement in one line naming the field, the fact, the seed and the step, and never trains."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hdreprel.cli import EXIT_DOMAIN, main
from hdreprel.declarations import DeclarationError, bundled_domains
from hdreprel.envs.check import EnvironmentMismatch, check_domain, preflight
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


def test_swapped_fields_are_named_with_their_fact_seed_and_step(tmp_path: Path) -> None:
    pl = copy_domain("taxi", tmp_path, SWAPPED)
    report = check_domain(pl, ["1"], steps=50)
    lines = report.lines()
    assert lines and all("\n" not in line for line in lines)
    first = report.disagreements[0]
    assert (first.seed, first.step) == (0, 0)
    # the field that now reads at(p1,_) decodes the facts' dest(p1,_) value, and back
    whats = {d.what for d in report.disagreements}
    assert {"field 0 dest(p1,_)", "field 2 at(p1,_)"} <= whats
    text = "\n".join(lines)
    assert "taxi.pl: task 1, seed 0, step 0: field 2 at(p1,_): entries 5-8" in text
    assert 'which info["facts"] does not give; it gives at(p1,' in text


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
        return copy_domain("taxi", folder, SWAPPED), "1", "field 2 at(p1,_): entries 5-8"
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
    assert only.more == 30  # every step after the reset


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
