"""The planner-only ablation (``--abstraction full``, issue 28): every option's network sees
the whole observation, the image, the whole latent reading and the whole object vector, its
argument's fields marked; the default (``closure``) keeps the closure's selection."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_run_folder import TINY, one_line

from hdreprel.agents import HDRePReLAgent
from hdreprel.agents.inputs import ClosureSelection, WholeObservation
from hdreprel.agents.readback import option_input
from hdreprel.cli import EXIT_BAD_INPUT, EXIT_RUN, main
from hdreprel.config import TrainConfig
from hdreprel.envs import make_task
from hdreprel.knowledge import Domain, Option
from hdreprel.runs.build import build_agent
from hdreprel.runs.folder import RunFolder
from hdreprel.runs.memory import memory_parts

FULL = ["--abstraction", "full"]


def _agent(domain: str, task: str, **changes: Any) -> tuple[HDRePReLAgent, Any, dict[str, Any]]:
    """An HDRePReL agent of ``domain``'s ``task`` and its environment's first observation."""
    config = TrainConfig.for_domain(domain, task=task, update_dtype="float32", **changes)
    env = make_task(domain, task)
    agent = build_agent(config, env)
    assert isinstance(agent, HDRePReLAgent)
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    return agent, obs, info


def _closure_input(domain: Domain, option: Option, objects: Any, latent: Any, agent: Any) -> Any:
    """``option``'s input as the closure selects it, written out from the domain's answers:
    its latent fields' entries, its structured fields' entries, its argument marks."""
    layout = domain.layout(agent.inputs.slots)
    grounder = agent.latents.grounder
    front = latent[grounder.entries(domain.latent_fields(option))]
    structured = objects[layout.entries(domain.input_fields(option, agent.inputs.slots))]
    marks = np.asarray(domain.argument_marks(option, agent.inputs.slots), dtype=np.float32)
    return np.concatenate([front, structured, marks])


@pytest.mark.parametrize(
    ("domain", "task", "options"),
    [
        ("taxi", "3", [Option("pick", ("p1",)), Option("pick", ("p2",)), Option("drop", ("p3",))]),
        (
            "craftworld",
            "make_bread",
            [Option("go_to", ("axe",)), Option("go_to", ("wheat",)), Option("pick", ("axe",))],
        ),
    ],
)
def test_full_inputs_are_the_whole_observation(
    domain: str, task: str, options: list[Option]
) -> None:
    agent, obs, info = _agent(domain, task, abstraction="full")
    assert isinstance(agent.inputs.selection, WholeObservation)
    objects, truth = obs["objects"], agent.latents.truth
    layout = agent.domain.layout(agent.inputs.slots)
    assert len(truth) == agent.latents.dim > 0  # the whole latent reading, taxi's and the agent's
    for option in options:
        spec = agent.inputs.spec(option)
        # every option sees the image (Craftworld's pick too, whose closure has no img:)
        assert spec.uses_image and spec.latent_dim == len(truth)
        assert spec.vector_dim == len(truth) + len(objects) + len(layout.fields)
        image, vector = agent.abstract_state(option, obs, truth)
        assert image is obs["image"]
        # the argument's own fields (those its closure's templates with the argument select)
        # are marked over the whole vector, in vector order
        closure = ClosureSelection(agent.domain, agent.inputs.slots).option_fields(option)
        own = {f for f, mine in zip(closure.fields, closure.argument, strict=True) if mine}
        marks = [float(f.index in own) for f in layout.fields]
        assert sum(marks) >= 1
        np.testing.assert_array_equal(vector, np.concatenate([truth, objects, marks]))
        # read back, the vector says what the whole object vector says, the argument's own
        # fields as its role
        literals, latent = option_input(agent.inputs, option, vector, info["facts"])
        assert {lit.literal for lit in literals if lit.holds} == layout.decode(objects)
        assert {lit.field for lit in literals} == {f.index for f in layout.fields}
        assert {lit.field for lit in literals if lit.role} == own
        assert {lit.field for lit in literals if lit.mark} == own
        assert len(latent) == len(agent.domain.latent_layout().fields)
        assert all(reading.agrees for reading in latent)
    # groundings of one lifted option read the same entries; only their marks differ
    first, second = options[0], options[1]
    assert agent.inputs.spec(first) == agent.inputs.spec(second)
    assert not np.array_equal(agent.inputs.marks(first), agent.inputs.marks(second))


@pytest.mark.parametrize(
    ("domain", "task", "option"),
    [
        ("taxi", "3", Option("pick", ("p2",))),
        ("craftworld", "make_bread", Option("go_to", ("axe",))),
        ("craftworld", "make_bread", Option("pick", ("axe",))),
    ],
)
def test_the_default_keeps_the_closure_selection(domain: str, task: str, option: Option) -> None:
    agent, obs, _ = _agent(domain, task)
    assert agent.config.agent.abstraction == "closure"
    assert isinstance(agent.inputs.selection, ClosureSelection)
    truth = agent.latents.truth
    image, vector = agent.abstract_state(option, obs, truth)
    expected = _closure_input(agent.domain, option, obs["objects"], truth, agent)
    np.testing.assert_array_equal(vector, expected)
    sees = bool(agent.domain.lifted_closure(option.name, len(option.args)).latent)
    assert (image is not None) == sees == agent.inputs.spec(option).uses_image


def test_full_counts_larger_inputs_in_the_memory_estimate() -> None:
    closure = TrainConfig.for_domain("craftworld", task="make_bread", update_dtype="float32")
    full = closure.replace(abstraction="full")
    small, large = memory_parts(closure), memory_parts(full)
    # Craftworld's pick and drop get the image and a CNN: each buffer holds its pixels
    assert large["replay buffers"] > small["replay buffers"]
    assert large["networks"] > small["networks"]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ablation") / "full"
    assert main(["train", "--out", str(out), *TINY, *FULL, "--seed", "3"]) == 0
    return out


def test_a_full_run_trains_resumes_and_evaluates(
    full_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = json.loads((full_run / "config.json").read_text())
    assert config["abstraction"] == "full" and config["argument_marks"]
    networks = RunFolder(full_run).load_checkpoint()["networks"]
    assert {"pick/1", "drop/1"} <= set(networks)
    # half the steps, then --resume: the same metrics.csv as the run trained at once
    halves = tmp_path / "halves"
    steps = TINY.index("--steps") + 1
    half = [*TINY[:steps], "300", *TINY[steps + 1 :]]
    assert main(["train", "--out", str(halves), *half, *FULL, "--seed", "3"]) == 0
    assert main(["train", "--out", str(halves), "--resume", "--steps", "600", "--quiet"]) == 0
    assert (halves / "metrics.csv").read_text() == (full_run / "metrics.csv").read_text()
    capsys.readouterr()
    assert main(["eval", str(full_run), "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and 0.0 <= result["success_rate"] <= 1.0


def test_a_full_run_can_be_explained_and_probed(
    full_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    assert main(["explain", str(full_run), "--steps", "3"]) == 0
    out = capsys.readouterr().out
    assert "input of pick(p1): at(p1," in out  # the argument's own fields, marked
    assert main(["explain", str(full_run), "--probe", "--maps", "1", "--json"]) == 0


def test_a_full_run_takes_no_other_number_of_objects(
    full_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the whole object vector grows with the passengers, as the baseline's does
    capsys.readouterr()
    assert main(["eval", str(full_run), "--passengers", "5", "--episodes", "1"]) == EXIT_RUN
    line = one_line(capsys.readouterr().err)
    assert "do not fit this environment" in line


def test_a_bad_abstraction_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x"
    capsys.readouterr()
    argv = ["train", "--out", str(out), *TINY, "--abstraction", "bogus"]
    assert main(argv) == EXIT_BAD_INPUT
    line = one_line(capsys.readouterr().err)
    assert "abstraction='bogus'" in line and "expected one of closure, full" in line
    assert not out.exists()


def test_an_old_config_without_the_field_is_the_closure() -> None:
    data = TrainConfig.of(update_dtype="float32").to_json()
    del data["abstraction"]
    assert TrainConfig.from_json(data).agent.abstraction == "closure"
