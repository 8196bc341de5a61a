"""The grounding network: what it learns from, what it reads, and where its reading goes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from hdreprel.agents import DQNAgent, HDRePReLAgent, Step
from hdreprel.agents.readback import latent_readings
from hdreprel.config import TrainConfig
from hdreprel.errors import CheckpointError
from hdreprel.knowledge import Field, ObservationLayout, Option, load_domain
from hdreprel.learning.grounding import GroundingNetwork, LatentGrounder, LatentHead
from hdreprel.runs.build import build_agent, make_env
from hdreprel.runs.loop import train


def test_latent_layout_and_truth() -> None:
    taxi = load_domain("taxi")
    layout = taxi.latent_layout()
    assert [(f.codec, f.cell, f.scale, f.width) for f in layout.fields] == [
        ("cell", ("taxi_at(", ")"), 8, 2)
    ]
    assert layout.fields[0].template == "taxi_at(_)"
    assert layout.fields[0].cell_fact(7, 0) == "taxi_at(cell(7,0))"
    grounder = LatentGrounder(layout, (1, 8, 8), batch_size=4, capacity=10)
    facts = ["taxi_at(cell(7,0))", "at(p1,r)"]
    np.testing.assert_array_equal(grounder.classes(facts), [56])  # row 7 * 8 + column 0
    truth = grounder.truth(facts)  # one-hot row 7, then one-hot column 0
    assert grounder.dim == 16 and truth.shape == (16,)
    np.testing.assert_array_equal(np.flatnonzero(truth), [7, 8])
    # a latent fact that holds nowhere is the last class, all zeros as input
    np.testing.assert_array_equal(grounder.classes([]), [64])
    np.testing.assert_array_equal(grounder.truth([]), np.zeros(16))
    np.testing.assert_array_equal(grounder.entries([0]), np.arange(16))


def test_a_cell_field_needs_one_pixel_per_cell() -> None:
    with pytest.raises(ValueError, match="needs an image of 8x8 pixels"):
        LatentGrounder(load_domain("taxi").latent_layout(), (1, 10, 10))


@pytest.mark.parametrize("image_shape", [(1, 8, 8), (2, 5, 5)])
def test_grounding_network_is_a_3x3_convolution_as_unfold_computes_it(
    image_shape: tuple[int, int, int],
) -> None:
    torch.manual_seed(0)
    _, h, w = image_shape
    cell = LatentHead(Field(0, 0, 2, "cell", cell=("a(", ")"), scale=h))
    network = GroundingNetwork(image_shape, (cell, cell))
    images = torch.rand(3, *image_shape)
    # the textbook version: F.unfold's neighbourhoods through the same layers
    patches = F.unfold(images, 3, padding=1).transpose(1, 2)
    maps = network.pixels(patches)
    logits = network(images)
    assert len(logits) == 2
    for f, x in enumerate(logits):
        assert x.shape == (3, h * w + 1)
        assert torch.equal(x[:, :-1], maps[..., f])
        assert torch.equal(x[:, -1], network.absent[f].expand(3))


GARDEN = ObservationLayout(
    5,
    (
        Field(0, 0, 2, "cell", cell=("gardener_at(", ")"), scale=7),
        Field(1, 2, 1, "flag", entries=("can_full",)),
        Field(2, 3, 2, "one_hot", entries=("level(low)", "level(high)")),
    ),
)
"""A garden's latent layout: the gardener's cell, a flag (a full can) and a one-hot value."""


def test_flag_and_one_hot_latent_fields_have_their_classes_and_entries() -> None:
    grounder = LatentGrounder(GARDEN, (1, 7, 7), batch_size=4, capacity=10)
    assert [h.width for h in grounder.heads] == [14, 1, 2] and grounder.dim == 17
    facts = ["gardener_at(cell(2,3))", "can_full", "level(high)", "watered(p1)"]
    # the cell, the flag's one value (0: its fact holds), the second level
    np.testing.assert_array_equal(grounder.classes(facts), [2 * 7 + 3, 0, 1])
    np.testing.assert_array_equal(np.flatnonzero(grounder.truth(facts)), [2, 7 + 3, 14, 16])
    # nothing holds: each field's last class, all zeros as input
    np.testing.assert_array_equal(grounder.classes([]), [49, 1, 2])
    np.testing.assert_array_equal(grounder.truth([]), np.zeros(17))
    np.testing.assert_array_equal(grounder.entries([2, 1]), [15, 16, 14])
    logits = grounder.network(torch.zeros(3, 1, 7, 7))
    assert [tuple(x.shape) for x in logits] == [(3, 50), (3, 2), (3, 3)]
    # read back: the facts the entries stand for, beside the facts' own
    readings = latent_readings(GARDEN, [1, 2], np.asarray([0, 1, 0], np.float32), facts)
    assert [str(r) for r in readings] == [
        "img:can_full: read can_full=0 != true can_full  <-- MISREAD",
        "img:level(_): read level(low) != true level(high)  <-- MISREAD",
    ]
    assert str(latent_readings(GARDEN, [1], np.ones(1, np.float32), facts)[0]) == (
        "img:can_full: read can_full = true"
    )


def test_the_grounding_network_learns_a_flag_off_the_image() -> None:
    """A full can is drawn as the gardener's brighter pixel (1 instead of 0.5): the flag's
    class is read off whichever pixel shows it, beside the cell read off the same pixel."""
    layout = ObservationLayout(3, GARDEN.fields[:2])
    torch.manual_seed(0)
    grounder = LatentGrounder(layout, (1, 7, 7), lr=3e-3, capacity=2000)
    rng = np.random.default_rng(0)

    def example(cell: int, full: bool) -> tuple[np.ndarray, list[str]]:
        image = np.zeros((1, 7, 7), dtype=np.float32)
        image[0, cell // 7, cell % 7] = 1.0 if full else 0.5
        facts = [f"gardener_at(cell({cell // 7},{cell % 7}))"] + (["can_full"] if full else [])
        return image, facts

    for _ in range(1000):
        image, facts = example(int(rng.integers(49)), bool(rng.integers(2)))
        grounder.add(image, grounder.classes(facts))
    losses = [grounder.update(rng) for _ in range(300)]
    assert losses[0] is not None and losses[-1] is not None and losses[-1] < 0.1 * losses[0]
    every = [example(cell, full) for cell in range(49) for full in (False, True)]
    images = np.stack([image for image, _ in every])
    truths = np.stack([grounder.classes(facts) for _, facts in every])
    accuracy = np.mean(grounder.read_classes(images) == truths, axis=0)
    assert accuracy.min() >= 0.95, accuracy


def test_options_read_the_latent_entries_their_closure_names() -> None:
    taxi, craft = load_domain("taxi"), load_domain("craftworld")
    assert taxi.latent_fields("pick(p1)") == taxi.latent_fields("drop(p3)") == (0,)
    assert craft.latent_fields("go_to(axe)") == (0,)
    assert craft.latent_fields("pick(axe)") == ()  # eq. 3: pick sees no img: literal


def test_grounder_learns_where_the_craftworld_agent_is() -> None:
    """Supervised by the facts of random states, it reads the agent's cell off held-out
    images of other maps."""
    config = TrainConfig.of(domain="craftworld", task="make_bread")
    env = make_env(config)
    domain = load_domain("craftworld")
    grounder = LatentGrounder(domain.latent_layout(), (1, 10, 10), lr=3e-3, capacity=5000)
    rng = np.random.default_rng(0)

    def states(n: int, seed: int) -> list[tuple[np.ndarray, frozenset[str]]]:
        out = []
        obs, info = env.reset(seed=seed)
        for t in range(n):
            out.append((obs["image"], info["facts"]))
            obs, _, terminated, truncated, info = env.step(int(rng.integers(4)))
            if terminated or truncated or t % 20 == 19:
                obs, info = env.reset()
        return out

    for image, facts in states(4000, 0):
        grounder.add(image, grounder.classes(facts))
    losses = [grounder.update(rng) for _ in range(500)]
    assert losses[-1] is not None and losses[0] is not None and losses[-1] < 0.1 * losses[0]
    held_out = states(400, 12345)
    images = np.stack([image for image, _ in held_out])
    truths = np.stack([grounder.truth(facts) for _, facts in held_out])
    accuracy = np.mean(np.all(grounder.read(images) == truths, axis=1))
    assert accuracy >= 0.95, accuracy


def random_steps(
    agent: HDRePReLAgent | DQNAgent, env: gymnasium.Env[Any, Any], obs: Any, n: int
) -> None:
    """``n`` training steps with random actions from ``obs``."""
    rng = np.random.default_rng(0)
    for _ in range(n):
        action = agent.act(obs, 1.0, rng)
        next_obs, reward, terminated, truncated, info = env.step(action)
        agent.observe(Step(obs, action, float(reward), next_obs, info, terminated, truncated))
        obs = next_obs


def started(agent_kind: str) -> tuple[gymnasium.Env[Any, Any], Any, Any]:
    """A taxi env, an agent of ``agent_kind`` with the default config, and the first obs."""
    config = TrainConfig.of(agent=agent_kind, seed=0)
    env = make_env(config)
    agent = build_agent(config, env)
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    return env, agent, obs


def test_transitions_hold_the_truth_and_acting_reads_the_image() -> None:
    env, agent, obs = started("hdreprel")
    assert isinstance(agent, HDRePReLAgent) and agent.grounder is not None
    option = agent.executor.current
    assert option is not None
    truth = agent.latents.truth
    # the acting input carries the (untrained) network's reading, not the facts
    assert agent.grounder is not None
    read = agent.grounder.read_one(obs["image"])
    np.testing.assert_array_equal(agent.policy_input(obs)[2][:16], read)
    random_steps(agent, env, obs, 5)  # fill the 3-step window and move on
    buffer = agent.learner(option).buffer
    assert len(buffer) >= 1
    np.testing.assert_array_equal(buffer.stored()["vectors"][0, :16], truth)
    assert len(agent.grounder) == 6  # reset + 5 steps
    # the reads were counted against the facts
    assert agent.grounder.error_rate() is not None


def test_dqn_baseline_reads_the_latent_vector_first() -> None:
    env, agent, obs = started("dqn")
    assert isinstance(agent, DQNAgent) and agent.grounder is not None
    truth = agent.latents.truth
    vector = agent.policy_input(obs)[2]
    assert vector.shape == (16 + obs["objects"].shape[0],)
    np.testing.assert_array_equal(vector[16:], obs["objects"])
    random_steps(agent, env, obs, 3)
    np.testing.assert_array_equal(agent.learner.buffer.stored()["vectors"][0, :16], truth)


def test_switched_off_gives_the_papers_inputs() -> None:
    config = TrainConfig.of(ground_latents=False)
    env = make_env(config)
    agent = build_agent(config, env)
    assert isinstance(agent, HDRePReLAgent) and agent.grounder is None
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    drop = Option("drop", ("p1",))
    np.testing.assert_array_equal(
        agent.abstract_state(drop, obs)[1], agent.inputs.select(drop, obs["objects"])
    )
    assert "grounding" not in agent.loss_names


def test_saved_configs_without_a_later_field_load_as_trained() -> None:
    """Fields added after a run was saved load with the value the run was trained with."""
    data = TrainConfig().to_json()
    names = (
        "ground_latents",
        "hindsight",
        "mask_noops",
        "mask_targets",
        "argument_marks",
        "update_dtype",
    )
    for name in names:
        del data[name]
    config = TrainConfig.from_json(data)
    agent, learner = config.agent, config.learner
    assert (agent.ground_latents, agent.hindsight, agent.argument_marks) == (False, 0, False)
    assert (agent.mask_noops, agent.mask_targets, agent.target_masks) == (False, False, False)
    assert learner.update_dtype == "float32"


@pytest.mark.parametrize("name", ["ground_latents", "argument_marks"])
def test_transfer_needs_the_same_inputs(tmp_path: Path, name: str) -> None:
    base = TrainConfig.of(steps=200, eval_every=200, eval_episodes=1, learning_starts=128)
    train(base.replace(**{name: False}), tmp_path / "a", progress=False)
    with pytest.raises(CheckpointError, match=f"{name}=False"):
        train(base, tmp_path / "b", transfer=tmp_path / "a", progress=False)
    assert not (tmp_path / "b").exists()
