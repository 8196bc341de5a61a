"""The deep-RL building blocks: double-DQN targets, networks, replay buffer, the learner."""

from __future__ import annotations

import copy
import dataclasses
import io
import re
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import torch

from hdreprel.config import DQNConfig
from hdreprel.learning.dqn import DoubleDQN, double_dqn_targets, masked_argmax
from hdreprel.learning.dtypes import UPDATE_DTYPES
from hdreprel.learning.nets import ImageEncoder, QNetwork, _linear
from hdreprel.learning.replay import Batch, ReplayBuffer

TAXI_IMAGE = (1, 8, 8)
CRAFT_IMAGE = (1, 10, 10)
N_ACTIONS = 6  # taxi's and Craftworld's


def learner_config(**changes: Any) -> DQNConfig:
    """The learner config these tests were written with: float32 updates (``auto`` picks
    bfloat16 on a CPU with AMX units), and the learning rate and Huber threshold that
    DQNConfig defaulted to before it took a run's defaults (1e-3, 10)."""
    return DQNConfig(**{"lr": 3e-3, "huber_delta": 1.0, "update_dtype": "float32", **changes})


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread() -> Iterator[None]:
    """One thread, as training runs: networks this small only lose from a second one, and a
    busy machine makes OpenMP's waiting threads far slower still."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# --- double-DQN targets ---------------------------------------------------------------------


def test_double_dqn_targets_by_hand() -> None:
    rewards = torch.tensor([1.0, -0.1, 30.0])
    dones = torch.tensor([0.0, 0.0, 1.0])
    next_q_online = torch.tensor(
        [
            [0.0, 2.0, 1.0],  # online picks action 1
            [5.0, 5.0, 4.0],  # a tie: the first maximum, action 0
            [9.0, 0.0, 0.0],  # terminal: whatever it picks is not bootstrapped
        ]
    )
    next_q_target = torch.tensor(
        [
            [10.0, 3.0, 7.0],  # target's own max is 10 (action 0), but action 1 is valued: 3
            [6.0, 8.0, 1.0],
            [100.0, 100.0, 100.0],
        ]
    )
    # y0 = 1.0  + 0.5 * (1 - 0) * Q_target(s', 1) = 1.0 + 0.5 * 3 = 2.5  (plain DQN: 1 + 5 = 6)
    # y1 = -0.1 + 0.5 * (1 - 0) * Q_target(s', 0) = -0.1 + 0.5 * 6 = 2.9
    # y2 = 30   + 0.5 * (1 - 1) * 100             = 30
    targets = double_dqn_targets(rewards, dones, 0.5, next_q_online, next_q_target)
    torch.testing.assert_close(targets, torch.tensor([2.5, 2.9, 30.0]))


def test_masked_targets_bootstrap_from_the_best_allowed_action() -> None:
    """The masks take the online network's choice among the allowed actions: the value of
    the policy that acts, not of a masked action it never takes."""
    rewards, dones = torch.tensor([-1.0, -1.0]), torch.tensor([0.0, 0.0])
    next_q_online = torch.tensor([[21.0, 17.4, 16.6], [21.0, 17.4, 16.6]])
    next_q_target = torch.tensor([[20.0, 18.0, 16.0], [20.0, 18.0, 16.0]])
    masks = torch.tensor([[False, True, True], [True, True, True]])
    # row 0: action 0 is masked, the online choice among 1 and 2 is 1: -1 + 0.5 * 18 = 8
    # row 1: everything allowed, as without masks: -1 + 0.5 * 20 = 9
    targets = double_dqn_targets(rewards, dones, 0.5, next_q_online, next_q_target, masks)
    torch.testing.assert_close(targets, torch.tensor([8.0, 9.0]))
    unmasked = double_dqn_targets(rewards, dones, 0.5, next_q_online, next_q_target)
    torch.testing.assert_close(unmasked, torch.tensor([9.0, 9.0]))


# --- networks -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("image_shape", "channels", "kernel", "out_dim"),
    [
        (TAXI_IMAGE, (16, 32), 4, 32 * 2 * 2),  # 8 -> 5 -> 2
        (CRAFT_IMAGE, (16, 32), 4, 32 * 4 * 4),  # 10 -> 7 -> 4
        (CRAFT_IMAGE, (8,), 3, 8 * 8 * 8),  # 10 -> 8
        ((3, 9, 7), (4, 6), 2, 6 * 7 * 5),  # 9x7 -> 8x6 -> 7x5
    ],
)
def test_encoder_sizes_by_dry_forward(
    image_shape: tuple[int, int, int], channels: tuple[int, ...], kernel: int, out_dim: int
) -> None:
    encoder = ImageEncoder(image_shape, channels, kernel)
    assert encoder.out_dim == out_dim
    assert encoder(torch.zeros(5, *image_shape)).shape == (5, out_dim)


def test_encoder_rejects_an_image_too_small_for_its_layers() -> None:
    with pytest.raises(ValueError, match="too small"):
        ImageEncoder((1, 6, 6), (16, 32), 4)  # 6 -> 3 -> 0


@pytest.mark.parametrize("image_shape", [TAXI_IMAGE, CRAFT_IMAGE, (3, 9, 7), (2, 12, 12)])
def test_encoder_is_the_convolution_in_value_and_gradient(
    image_shape: tuple[int, int, int],
) -> None:
    """Whichever way each layer is computed (im2col or native), it is F.conv2d's result."""
    torch.manual_seed(0)
    encoder = ImageEncoder(image_shape)
    image = torch.rand(7, *image_shape)
    fast = encoder(image)
    reference = encoder.reference_forward(image)
    torch.testing.assert_close(fast, reference)
    weights = torch.randn_like(fast)
    fast_grads = torch.autograd.grad((fast * weights).sum(), list(encoder.parameters()))
    ref_grads = torch.autograd.grad((reference * weights).sum(), list(encoder.parameters()))
    for got, expected in zip(fast_grads, ref_grads, strict=True):
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5)


def test_encoder_passes_gradcheck() -> None:
    encoder = ImageEncoder((2, 6, 5), (3, 2), 2).double()
    assert [plan.block for _, plan in encoder.layers] == [4, 1]  # a row band, then im2col
    image = torch.rand(2, 2, 6, 5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(encoder, (image,))


def test_qnetwork_shapes_with_and_without_each_input() -> None:
    both = QNetwork(TAXI_IMAGE, 27, N_ACTIONS)
    assert both(torch.rand(4, *TAXI_IMAGE), torch.rand(4, 27)).shape == (4, 6)
    image_only = QNetwork(CRAFT_IMAGE, 0, n_actions=5)
    assert image_only(torch.rand(3, *CRAFT_IMAGE), torch.zeros(3, 0)).shape == (3, 5)
    vector_only = QNetwork(None, 9, N_ACTIONS, hidden=(32,))
    assert vector_only.encoder is None
    assert vector_only(None, torch.rand(2, 9)).shape == (2, 6)
    with pytest.raises(ValueError, match="reads an image"):
        both(None, torch.rand(4, 27))
    with pytest.raises(ValueError, match="image, a vector, or both"):
        QNetwork(None, 0, N_ACTIONS)


# --- replay buffer --------------------------------------------------------------------------


def _transition(i: int, image_shape: tuple[int, int, int] | None, vector_dim: int) -> Any:
    """Transition number ``i``: every field says ``i`` somehow."""
    image = None
    next_image = None
    if image_shape is not None:
        image = np.full(image_shape, (i % 3) / 2, dtype=np.float32)
        next_image = np.full(image_shape, ((i + 1) % 3) / 2, dtype=np.float32)
    vector = np.full(vector_dim, i, dtype=np.float32)
    return image, vector, i, float(i) / 10, next_image, vector + 0.5, i % 4 == 0


def test_replay_ring_overwrites_the_oldest() -> None:
    buffer = ReplayBuffer(3, None, 1)
    for i in range(5):
        buffer.add(*_transition(i, None, 1))
    assert len(buffer) == 3
    batch = buffer.sample(300, np.random.default_rng(0))
    assert set(batch.actions.tolist()) == {2, 3, 4}  # 0 and 1 were overwritten
    state = buffer.state_dict()
    assert state["actions"].tolist() == [3, 4, 2]  # slots 0 and 1 took the newest
    assert state["position"] == 2


def test_replay_stores_image_values_exactly_as_uint8_codes() -> None:
    levels = np.array([0.0, 0.5, 1.0], dtype=np.float32)
    image = np.random.default_rng(1).choice(levels, size=CRAFT_IMAGE).astype(np.float32)
    buffer = ReplayBuffer(1, CRAFT_IMAGE, 2)  # full: a further add overwrites slot 0
    buffer.add(image, np.zeros(2, np.float32), 1, 0.0, 1.0 - image, np.zeros(2, np.float32), False)
    assert buffer.state_dict()["images"].dtype == np.uint8
    batch = buffer.sample(2, np.random.default_rng(0))
    assert batch.images is not None and batch.next_images is not None
    assert batch.images.dtype == torch.float32
    assert torch.equal(batch.images[0], torch.from_numpy(image))
    assert torch.equal(batch.next_images[1], torch.from_numpy(1.0 - image))
    before = buffer.state_dict()
    for bad in (0.3, -0.5, 128.0, np.nan):  # not a code, negative, past 255 / 2, NaN
        spoiled = image.copy()
        spoiled[0, 4, 4] = bad
        with pytest.raises(ValueError, match="exactly"):  # on next_image: nothing is written
            buffer.add(
                1 - image, np.zeros(2, np.float32), 1, 0.0, spoiled, np.zeros(2, np.float32), True
            )
        with pytest.raises(ValueError, match="exactly"):
            buffer.add(
                spoiled, np.zeros(2, np.float32), 1, 0.0, image, np.zeros(2, np.float32), False
            )
    after = buffer.state_dict()
    assert all(np.array_equal(before[k], after[k]) for k in ("images", "next_images", "dones"))
    odd = np.full(CRAFT_IMAGE, 0.3, dtype=np.float32)
    floats = ReplayBuffer(4, CRAFT_IMAGE, 0, image_scale=None)
    floats.add(odd, np.zeros(0, np.float32), 0, 0.0, odd, np.zeros(0, np.float32), True)
    floats_batch = floats.sample(1, np.random.default_rng(0))
    assert floats_batch.images is not None
    assert torch.equal(floats_batch.images[0], torch.from_numpy(odd))


@pytest.mark.parametrize(
    ("image_shape", "vector_dim"), [(TAXI_IMAGE, 27), (None, 5), (CRAFT_IMAGE, 0)]
)
def test_replay_sample_shapes_and_dtypes(
    image_shape: tuple[int, int, int] | None, vector_dim: int
) -> None:
    buffer = ReplayBuffer(50, image_shape, vector_dim)
    for i in range(20):
        buffer.add(*_transition(i, image_shape, vector_dim))
    batch = buffer.sample(16, np.random.default_rng(0))
    assert len(batch) == 16
    if image_shape is None:
        assert batch.images is None and batch.next_images is None
    else:
        assert batch.images is not None and batch.next_images is not None
        assert batch.images.shape == batch.next_images.shape == (16, *image_shape)
    assert batch.vectors.shape == batch.next_vectors.shape == (16, vector_dim)
    assert batch.actions.shape == batch.rewards.shape == batch.dones.shape == (16,)
    assert batch.actions.dtype == torch.int64
    assert {batch.vectors.dtype, batch.rewards.dtype, batch.dones.dtype} == {torch.float32}
    # Each sampled row is one stored transition, all fields from the same one.
    number = batch.actions
    torch.testing.assert_close(batch.rewards, number.float() / 10)
    torch.testing.assert_close(batch.dones, (number % 4 == 0).float())
    if vector_dim:
        torch.testing.assert_close(batch.next_vectors[:, 0], number.float() + 0.5)


def test_replay_keeps_the_next_states_action_masks() -> None:
    """A buffer made with ``n_actions`` keeps each transition's next mask as the actions it
    allows: no mask, or one that allows nothing, allows every action (as greedy acting
    reads one); a buffer made without keeps none."""
    buffer = ReplayBuffer(8, None, 1, n_actions=3)
    masks = [np.array([0, 1, 1], np.int8), None, np.zeros(3, np.int8), np.array([1, 0, 0])]
    for i, mask in enumerate(masks):
        vector = np.array([i], np.float32)
        buffer.add(None, vector, i, 0.0, None, vector, False, next_mask=mask)
    batch = buffer.sample(32, np.random.default_rng(0))
    assert batch.next_masks is not None and batch.next_masks.dtype == torch.bool
    expected = torch.tensor([[0, 1, 1], [1, 1, 1], [1, 1, 1], [1, 0, 0]], dtype=torch.bool)
    assert torch.equal(batch.next_masks, expected[batch.actions])  # row i stored with mask i
    with pytest.raises(ValueError, match=r"action mask of shape \(6,\), this buffer's is \(3,\)"):
        buffer.add(None, vector, 0, 0.0, None, vector, False, next_mask=np.ones(6, np.int8))
    plain = ReplayBuffer(8, None, 1)
    plain.add(None, vector, 0, 0.0, None, vector, False, next_mask=masks[0])
    assert plain.sample(4, np.random.default_rng(0)).next_masks is None
    # a checkpoint's buffer keeps them, and one from before masks loads into a plain buffer
    resumed = ReplayBuffer(8, None, 1, n_actions=3)
    resumed.load_state_dict(buffer.state_dict())
    assert _batches_equal(
        buffer.sample(16, np.random.default_rng(1)), resumed.sample(16, np.random.default_rng(1))
    )
    old = {k: v for k, v in plain.state_dict().items() if k != "next_masks"}
    ReplayBuffer(8, None, 1).load_state_dict(old)
    with pytest.raises(ValueError, match="replay state lacks field next_masks"):
        ReplayBuffer(8, None, 1, n_actions=3).load_state_dict(old)


def _batches_equal(a: Batch, b: Batch) -> bool:
    fields = (
        "images",
        "vectors",
        "actions",
        "rewards",
        "next_images",
        "next_vectors",
        "dones",
        "next_masks",
    )
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        if (x is None) != (y is None) or (x is not None and not torch.equal(x, y)):
            return False
    return True


@pytest.mark.parametrize("filled", [7, 23])  # part full, and wrapped around
def test_replay_state_round_trip_gives_identical_future_samples(filled: int) -> None:
    buffer = ReplayBuffer(10, TAXI_IMAGE, 3)
    for i in range(filled):
        buffer.add(*_transition(i, TAXI_IMAGE, 3))
    saved = io.BytesIO()
    torch.save(buffer.state_dict(), saved)
    saved.seek(0)
    resumed = ReplayBuffer(10, TAXI_IMAGE, 3)
    resumed.load_state_dict(torch.load(saved, weights_only=False))
    assert len(resumed) == len(buffer)
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    for i in range(filled, filled + 4):  # sampling and adding interleaved, as in training
        assert _batches_equal(buffer.sample(8, rng_a), resumed.sample(8, rng_b))
        buffer.add(*_transition(i, TAXI_IMAGE, 3))
        resumed.add(*_transition(i, TAXI_IMAGE, 3))
    with pytest.raises(ValueError, match="vector_dim"):
        ReplayBuffer(10, TAXI_IMAGE, 4).load_state_dict(buffer.state_dict())


@pytest.mark.parametrize("n", [4, 9, 25])
def test_replay_add_batch_is_repeated_add(n: int) -> None:
    one_by_one = ReplayBuffer(10, TAXI_IMAGE, 2, n_actions=N_ACTIONS)
    batched = ReplayBuffer(10, TAXI_IMAGE, 2, n_actions=N_ACTIONS)
    for i in range(3):  # start mid-ring
        one_by_one.add(*_transition(i, TAXI_IMAGE, 2))
        batched.add(*_transition(i, TAXI_IMAGE, 2))
    rows = [_transition(i, TAXI_IMAGE, 2) for i in range(3, 3 + n)]
    masks = np.random.default_rng(n).integers(0, 2, (n, N_ACTIONS)).astype(np.int8)
    for row, mask in zip(rows, masks, strict=True):
        one_by_one.add(*row, next_mask=mask)
    columns = [np.stack([row[f] for row in rows]) for f in range(7)]
    batched.add_batch(*columns, next_masks=masks)
    a, b = one_by_one.state_dict(), batched.state_dict()
    assert a.keys() == b.keys()
    for key, value in a.items():
        assert np.array_equal(value, b[key]) if isinstance(value, np.ndarray) else value == b[key]


# --- the learner ----------------------------------------------------------------------------


def _random_batches(
    count: int, image_shape: tuple[int, int, int] | None, vector_dim: int, seed: int = 0
) -> list[Batch]:
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(256, image_shape, vector_dim)
    for _ in range(256):
        image = None if image_shape is None else rng.integers(0, 3, image_shape) / 2
        next_image = None if image_shape is None else rng.integers(0, 3, image_shape) / 2
        buffer.add(
            None if image is None else image.astype(np.float32),
            rng.random(vector_dim, dtype=np.float32),
            int(rng.integers(6)),
            float(rng.normal()),
            None if next_image is None else next_image.astype(np.float32),
            rng.random(vector_dim, dtype=np.float32),
            bool(rng.random() < 0.1),
        )
    return [buffer.sample(32, rng) for _ in range(count)]


def _parameters(dqn: DoubleDQN) -> list[torch.Tensor]:
    return [p.detach().clone() for p in dqn.online.parameters()]


def test_same_seed_gives_identical_parameters_after_updates() -> None:
    batches = _random_batches(20, TAXI_IMAGE, 10)
    runs = []
    for _ in range(2):
        dqn = DoubleDQN(learner_config(), TAXI_IMAGE, 10, N_ACTIONS, seed=3)
        losses = [dqn.update(batch) for batch in batches]
        runs.append((losses, _parameters(dqn)))
    assert runs[0][0] == runs[1][0]
    assert all(torch.equal(a, b) for a, b in zip(runs[0][1], runs[1][1], strict=True))
    other = DoubleDQN(learner_config(), TAXI_IMAGE, 10, N_ACTIONS, seed=4)
    assert not torch.equal(_parameters(other)[0], runs[0][1][0])


def test_seeded_construction_leaves_the_global_generator_alone() -> None:
    torch.manual_seed(11)
    expected = torch.rand(3)
    torch.manual_seed(11)
    DoubleDQN(learner_config(), None, 4, N_ACTIONS, seed=0)
    assert torch.equal(torch.rand(3), expected)


def _through_a_file(state: dict[str, Any]) -> dict[str, Any]:
    """``state`` saved by torch.save and loaded back, as a checkpoint is."""
    saved = io.BytesIO()
    torch.save(state, saved)
    saved.seek(0)
    loaded: dict[str, Any] = torch.load(saved, weights_only=False)
    return loaded


def test_checkpoint_round_trip_gives_same_q_values_and_same_next_update() -> None:
    batches = _random_batches(6, CRAFT_IMAGE, 8)
    dqn = DoubleDQN(learner_config(), CRAFT_IMAGE, 8, N_ACTIONS, seed=0)
    for batch in batches[:5]:
        dqn.update(batch)
    resumed = DoubleDQN(learner_config(), CRAFT_IMAGE, 8, N_ACTIONS, seed=99)
    resumed.load_state_dict(_through_a_file(dqn.state_dict()))
    assert resumed.updates == 5
    image = np.full(CRAFT_IMAGE, 0.5, dtype=np.float32)
    vector = np.linspace(0, 1, 8, dtype=np.float32)
    assert np.array_equal(dqn.q_values(image, vector), resumed.q_values(image, vector))
    assert dqn.update(batches[5]) == resumed.update(batches[5])
    assert all(
        torch.equal(a, b) for a, b in zip(_parameters(dqn), _parameters(resumed), strict=True)
    )
    for a, b in zip(dqn.target.parameters(), resumed.target.parameters(), strict=True):
        assert torch.equal(a, b)


def test_optimizer_state_stays_a_plain_adam_state() -> None:
    """The update calls Adam's fused kernel itself; a checkpoint's optimizer state must still
    load into, and step on, a plain torch.optim.Adam exactly as DoubleDQN steps it."""
    batches = _random_batches(4, TAXI_IMAGE, 5)
    dqn = DoubleDQN(learner_config(), TAXI_IMAGE, 5, N_ACTIONS, seed=0)
    for batch in batches[:3]:
        dqn.update(batch)
    params = [p.detach().clone().requires_grad_() for p in dqn.online.parameters()]
    plain = torch.optim.Adam(params, lr=dqn.config.lr, eps=dqn.config.adam_eps, fused=True)
    plain.load_state_dict(_through_a_file(dqn.state_dict())["optimizer"])
    dqn.update(batches[3])
    for p, q in zip(params, dqn.online.parameters(), strict=True):
        p.grad = q.grad.clone()
    plain.step()
    for p, q in zip(params, dqn.online.parameters(), strict=True):
        assert torch.equal(p, q)
        assert float(plain.state[p]["step"]) == float(dqn.optimizer.state[q]["step"]) == 4


def test_load_networks_from_transfers_networks_with_a_fresh_optimizer() -> None:
    source = DoubleDQN(learner_config(), TAXI_IMAGE, 5, N_ACTIONS, seed=0)
    for batch in _random_batches(3, TAXI_IMAGE, 5):
        source.update(batch)
    learner = DoubleDQN(learner_config(), TAXI_IMAGE, 5, N_ACTIONS, seed=1)
    learner.load_networks_from(source.network_state())
    image = np.zeros(TAXI_IMAGE, dtype=np.float32)
    vector = np.ones(5, dtype=np.float32)
    assert np.array_equal(learner.q_values(image, vector), source.q_values(image, vector))
    assert learner.optimizer.state_dict()["state"] == {}
    assert learner.updates == 0


def _first_weight(network: QNetwork) -> torch.Tensor:
    return dict(network.named_parameters())["mlp.0.weight"].detach().clone()


def test_target_network_steps() -> None:
    batches = _random_batches(3, None, 4)
    hard = DoubleDQN(
        learner_config(target_tau=1.0, target_update_every=2), None, 4, N_ACTIONS, seed=0
    )
    hard.update(batches[0])
    assert not torch.equal(_first_weight(hard.target), _first_weight(hard.online))
    hard.update(batches[1])
    assert torch.equal(_first_weight(hard.target), _first_weight(hard.online))

    polyak = DoubleDQN(learner_config(target_tau=0.25), None, 4, N_ACTIONS, seed=0)
    before = _first_weight(polyak.target)
    polyak.update(batches[2])
    expected = before + 0.25 * (_first_weight(polyak.online) - before)
    torch.testing.assert_close(_first_weight(polyak.target), expected)


def test_every_target_parameter_takes_the_polyak_step() -> None:
    """The target steps as one flat tensor: each of its parameters moves, none is left out."""
    dqn = DoubleDQN(learner_config(target_tau=0.25), TAXI_IMAGE, 4, N_ACTIONS, seed=0)
    before = [p.clone() for p in dqn.target.parameters()]
    dqn.update(_random_batches(1, TAXI_IMAGE, 4)[0])
    for b, t, o in zip(before, dqn.target.parameters(), dqn.online.parameters(), strict=True):
        torch.testing.assert_close(t, b + 0.25 * (o - b))


@pytest.mark.parametrize(("rows", "inputs", "outputs"), [(1280, 32, 80), (256, 155, 256)])
@pytest.mark.parametrize("relu", [True, False])
def test_bfloat16_layers_compute_what_linear_and_relu_compute(
    rows: int, inputs: int, outputs: int, relu: bool
) -> None:
    """A bfloat16 layer is one fused oneDNN call (where torch has it); its values are those of
    F.linear, then the ReLU, in bfloat16 (the shapes: taxi's first conv layer, the first
    hidden layer). The conv layers pass a transposed band matrix as the weight."""
    torch.manual_seed(0)
    x = torch.randn(rows, inputs).to(torch.bfloat16)
    band = torch.randn(inputs + 1, outputs).to(torch.bfloat16)
    weight, bias = band[:-1].t(), band[-1]
    expected = torch.nn.functional.linear(x, weight, bias)
    if relu:
        expected = expected.relu()
    assert torch.equal(_linear(x, weight, bias, relu=relu), expected)


def test_act_is_epsilon_greedy_and_greedy_draws_nothing() -> None:
    dqn = DoubleDQN(learner_config(), TAXI_IMAGE, 3, N_ACTIONS, seed=0)
    image = np.zeros(TAXI_IMAGE, dtype=np.float32)
    vector = np.array([0.1, 0.2, 0.3], dtype=np.float32)
    rng = np.random.default_rng(0)
    greedy = int(np.argmax(dqn.q_values(image, vector)))
    state = rng.bit_generator.state
    assert dqn.act(image, vector, 0.0, rng) == greedy
    assert rng.bit_generator.state == state
    explored = {dqn.act(image, vector, 1.0, rng) for _ in range(200)}
    assert explored == set(range(6))


def test_greedy_actions_keep_to_the_mask() -> None:
    q = torch.tensor([[3.0, 2.0, 1.0], [3.0, 2.0, 1.0], [3.0, 2.0, 1.0], [3.0, 2.0, 1.0]])
    masks = [np.array([0, 1, 1], np.int8), None, np.zeros(3, np.int8), np.array([0, 0, 1])]
    # the best allowed; no mask, or one that allows nothing: the plain argmax
    assert masked_argmax(q, masks).tolist() == [1, 0, 0, 2]
    assert masked_argmax(q).tolist() == [0, 0, 0, 0]
    dqn = DoubleDQN(learner_config(), TAXI_IMAGE, 3, N_ACTIONS, seed=0)
    image = np.zeros(TAXI_IMAGE, dtype=np.float32)
    vector = np.array([0.1, 0.2, 0.3], dtype=np.float32)
    order = np.argsort(-dqn.q_values(image, vector))
    mask = np.ones(6, np.int8)
    mask[order[0]] = 0
    assert dqn.act(image, vector, 0.0, np.random.default_rng(0), mask) == order[1]


def _learn_greedy_policy(dqn: DoubleDQN, buffer: ReplayBuffer, updates: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(updates):
        dqn.update(buffer.sample(64, rng))


@pytest.mark.parametrize("dtype", UPDATE_DTYPES)
def test_learns_a_two_state_chain_through_bootstrapping(dtype: str) -> None:
    """s0 --a0--> s1 (r 0); s0 --other--> end (r 0.1); s1 --a1--> end (r 1); s1 --other--> end.

    Taking a0 in s0 is only right through s1's bootstrapped value (0.99 > 0.1).
    """
    states = np.eye(2, dtype=np.float32)
    buffer = ReplayBuffer(64, None, 2)
    for action in range(6):
        if action == 0:
            buffer.add(None, states[0], 0, 0.0, None, states[1], False)
        else:
            buffer.add(None, states[0], action, 0.1, None, states[0], True)
        buffer.add(None, states[1], action, 1.0 if action == 1 else 0.0, None, states[1], True)
    dqn = DoubleDQN(learner_config(hidden=(64, 64), update_dtype=dtype), None, 2, N_ACTIONS, seed=0)
    _learn_greedy_policy(dqn, buffer, 600)
    rng = np.random.default_rng(0)
    assert dqn.act(None, states[0], 0.0, rng) == 0
    assert dqn.act(None, states[1], 0.0, rng) == 1
    q0 = dqn.q_values(None, states[0])
    assert q0[0] == pytest.approx(0.99, abs=0.1)


@pytest.mark.parametrize("dtype", UPDATE_DTYPES)
def test_learns_an_image_bandit(dtype: str) -> None:
    """The right action depends on where the 0.5 pixel is: the encoder's gradient works."""
    images = np.zeros((2, *TAXI_IMAGE), dtype=np.float32)
    images[0, 0, 3, 1] = 0.5  # left half: action 2 (left) pays
    images[1, 0, 3, 6] = 0.5  # right half: action 3 (right) pays
    buffer = ReplayBuffer(64, TAXI_IMAGE, 0)
    empty = np.zeros(0, dtype=np.float32)
    for context, paying in ((0, 2), (1, 3)):
        for action in range(6):
            reward = 1.0 if action == paying else 0.0
            buffer.add(images[context], empty, action, reward, images[context], empty, True)
    dqn = DoubleDQN(learner_config(update_dtype=dtype), TAXI_IMAGE, 0, N_ACTIONS, seed=0)
    _learn_greedy_policy(dqn, buffer, 300)
    rng = np.random.default_rng(0)
    assert dqn.act(images[0], empty, 0.0, rng) == 2
    assert dqn.act(images[1], empty, 0.0, rng) == 3


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("lr", 0.0),
        ("gamma", 1.5),
        ("gamma", -0.1),
        ("batch_size", 0),
        ("buffer_size", 64),  # below the batch size
        ("huber_delta", 0.0),
        ("target_tau", 0.0),
        ("target_tau", 1.5),
        ("target_update_every", 0),
        ("grad_clip", -1.0),
        ("adam_eps", 0.0),
        ("hidden", (256, 0)),
        ("channels", ()),
        ("channels", (16, 0)),
        ("kernel", 0),
        ("n_step", 0),
        ("update_dtype", "float16"),
    ],
)
def test_config_rejects_out_of_range_values(field: str, value: Any) -> None:
    with pytest.raises(
        ValueError, match=rf"config {field}={re.escape(repr(value))} is out of range: expected"
    ):
        DQNConfig(**{field: value})


def test_config_defaults_are_the_runs() -> None:
    """A learner's defaults are those of a run's learners (TrainConfig.learner); any number of
    conv layers and no gradient clipping are a learner's to have, not a run's."""
    config = DQNConfig()
    assert (config.lr, config.gamma, config.batch_size, config.huber_delta) == (
        1e-3,
        0.99,
        128,
        10.0,
    )
    assert (config.hidden, config.channels, config.kernel) == ((256, 256), (16, 32), 4)
    assert config.update_dtype in UPDATE_DTYPES  # auto, resolved for this machine
    assert DQNConfig(grad_clip=None).grad_clip is None
    assert DQNConfig(channels=(4,)).channels == (4,)


@pytest.mark.parametrize("n_actions", [1, 4, 9])
def test_the_q_value_head_has_one_output_per_action(n_actions: int) -> None:
    """The number of actions is the learner's argument (the environment's), not a setting."""
    dqn = DoubleDQN(learner_config(), TAXI_IMAGE, 3, n_actions, seed=0)
    image = np.zeros(TAXI_IMAGE, dtype=np.float32)
    vector = np.zeros(3, dtype=np.float32)
    assert dqn.q_values(image, vector).shape == (n_actions,)
    assert dqn.target.linears[-1].out_features == n_actions
    rng = np.random.default_rng(0)
    assert {dqn.act(image, vector, 1.0, rng) for _ in range(100)} == set(range(n_actions))
    with pytest.raises(ValueError, match="n_actions must be at least 1"):
        DoubleDQN(learner_config(), TAXI_IMAGE, 3, 0)


# --- the hand-written update against autograd ------------------------------------------------


class _AutogradUpdate:
    """The straightforward double-DQN update of a learner's starting networks: ``F.conv2d``
    (``reference_forward``) and ``nn.Sequential`` forward passes, autograd, torch's clipping
    and fused Adam, and the Polyak step. ``DoubleDQN.update`` must compute the same."""

    def __init__(self, dqn: DoubleDQN) -> None:
        self.config = dqn.config
        self.online = copy.deepcopy(dqn.online)
        self.target = copy.deepcopy(dqn.target)
        for p in self.online.parameters():
            p.grad = None
        self.optimizer = torch.optim.Adam(
            self.online.parameters(), lr=self.config.lr, eps=self.config.adam_eps, fused=True
        )

    @staticmethod
    def q(network: QNetwork, image: torch.Tensor | None, vector: torch.Tensor) -> torch.Tensor:
        features = vector
        if network.encoder is not None:
            assert image is not None
            embedding = network.encoder.reference_forward(image)
            features = torch.cat((embedding, vector), dim=1)
        q: torch.Tensor = network.mlp(features)
        return q

    def update(self, batch: Batch) -> float:
        config = self.config
        q = self.q(self.online, batch.images, batch.vectors)
        q_taken = q.gather(1, batch.actions.unsqueeze(1)).squeeze(1)
        with torch.no_grad():
            targets = double_dqn_targets(
                batch.rewards,
                batch.dones,
                config.gamma**batch.steps,
                self.q(self.online, batch.next_images, batch.next_vectors),
                self.q(self.target, batch.next_images, batch.next_vectors),
                batch.next_masks,
            )
        loss = torch.nn.functional.huber_loss(q_taken, targets, delta=config.huber_delta)
        self.optimizer.zero_grad()
        loss.backward()
        if config.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.online.parameters(), config.grad_clip)
        self.optimizer.step()
        with torch.no_grad():
            for t, o in zip(self.target.parameters(), self.online.parameters(), strict=True):
                t.lerp_(o, config.target_tau)
        return loss.item()


@pytest.mark.parametrize(
    ("image_shape", "vector_dim", "config"),
    [
        (TAXI_IMAGE, 27, learner_config()),  # taxi: both layers as row bands
        (CRAFT_IMAGE, 48, learner_config(grad_clip=None)),  # second layer as im2col
        (CRAFT_IMAGE, 0, learner_config(grad_clip=0.05)),  # image only, clipping every update
        (None, 9, learner_config(hidden=(32, 16, 8))),  # vector only, three hidden layers
        ((2, 9, 7), 3, learner_config(channels=(4,), kernel=3, hidden=(16,))),  # one conv layer
        ((2, 12, 11), 5, learner_config(channels=(4, 6, 5), kernel=3, hidden=(24,))),  # three
    ],
)
def test_update_is_the_autograd_update(
    image_shape: tuple[int, int, int] | None, vector_dim: int, config: DQNConfig
) -> None:
    batches = _random_batches(4, image_shape, vector_dim)
    n_step = torch.tensor([1.0, 3.0]).repeat(16)  # n-step transitions discount by gamma**3
    masks = torch.rand(32, N_ACTIONS, generator=torch.Generator().manual_seed(0)) < 0.7
    masks[::4] = True  # targets both with and without masked actions
    batches = [dataclasses.replace(b, steps=n_step, next_masks=masks) for b in batches]
    dqn = DoubleDQN(config, image_shape, vector_dim, N_ACTIONS, seed=0)
    reference = _AutogradUpdate(dqn)
    for i, batch in enumerate(batches):
        assert dqn.update(batch) == pytest.approx(reference.update(batch), rel=1e-5)
        # Adam's first step hardly depends on the gradient's size: compare the gradients too.
        expected_grads = {k: p.grad for k, p in reference.online.named_parameters()}
        for key, value in dqn.online.named_parameters():
            # sums in another order: on an AVX2-only CPU one element in 1536 is 3e-4 apart
            torch.testing.assert_close(value.grad, expected_grads[key], rtol=1e-3, atol=1e-6)
        # after the first step, an element whose first step moved by a part of lr (below) stays
        # that far apart: 1.7e-5 seen, within 5% of lr
        later = {"rtol": 1e-3, "atol": 0.05 * config.lr}
        tolerance = {"rtol": 1e-4, "atol": 1e-6} if i == 0 else later
        for name, network in (("online", dqn.online), ("target", dqn.target)):
            expected = dict(getattr(reference, name).named_parameters())
            for key, value in network.named_parameters():
                if i == 0:
                    # Adam's first step is lr * g / (|g| + eps): where |g| is not far above
                    # eps, the gradients' float rounding (within their tolerance above) moves
                    # it by a part of lr (seen on a CPU without AMX: 2.7e-5 at lr 1e-3);
                    # elsewhere it is lr * sign(g), exactly
                    well = expected_grads[key].abs() > 1e-6
                    torch.testing.assert_close(value[well], expected[key][well], **tolerance)
                    assert (value - expected[key]).abs().max() <= config.lr
                else:
                    torch.testing.assert_close(value, expected[key], **tolerance)


@pytest.mark.parametrize(
    ("image_shape", "vector_dim", "config"),
    [
        (TAXI_IMAGE, 27, learner_config(update_dtype="bfloat16")),
        (CRAFT_IMAGE, 48, learner_config(update_dtype="bfloat16", grad_clip=None)),
        (None, 9, learner_config(update_dtype="bfloat16", hidden=(32, 16))),
    ],
)
def test_bfloat16_update_is_the_float32_update_to_bfloat16_precision(
    image_shape: tuple[int, int, int] | None, vector_dim: int, config: DQNConfig
) -> None:
    """Its loss is the float32 update's within a few parts in a hundred (bfloat16 keeps 8
    bits of mantissa), every parameter's gradient within 15% of its norm (the first conv
    layer's, a sum that mostly cancels, is the least precise: about 12% here); the
    parameters, Adam and the Q-value head stay float32."""
    batches = _random_batches(3, image_shape, vector_dim)
    dqn = DoubleDQN(config, image_shape, vector_dim, N_ACTIONS, seed=0)
    for batch in batches:
        reference = _AutogradUpdate(dqn)  # float32, from where this learner stands
        assert dqn.update(batch) == pytest.approx(reference.update(batch), rel=3e-2)
        expected_grads = {k: p.grad for k, p in reference.online.named_parameters()}
        for key, value in dqn.online.named_parameters():
            assert value.dtype == torch.float32 and value.grad is not None
            expected = expected_grads[key]
            assert expected is not None
            error = float(torch.linalg.vector_norm(value.grad - expected))
            assert error <= 0.15 * float(torch.linalg.vector_norm(expected)) + 1e-6, key
    # a checkpoint holds float32 networks, and a restored learner updates as the original
    state = dqn.state_dict()
    assert all(v.dtype == torch.float32 for v in state["online"].values())
    twin = DoubleDQN(config, image_shape, vector_dim, N_ACTIONS, seed=1)
    twin.load_state_dict(_through_a_file(state))
    assert twin.update(batches[0]) == dqn.update(batches[0])
    for a, b in zip(twin.online.parameters(), dqn.online.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_return_bound_is_the_largest_terminal_reward_while_costs_stay_costs() -> None:
    buffer = ReplayBuffer(10, None, 1)
    v = np.zeros(1, dtype=np.float32)
    assert buffer.return_bound() is None
    buffer.add(None, v, 0, -1.0, None, v, False)
    buffer.add(None, v, 0, 29.0, None, v, True)
    buffer.add(None, v, 0, 59.0, None, v, True)
    assert buffer.return_bound() == 59.0
    copy_ = ReplayBuffer(10, None, 1)
    copy_.load_state_dict(buffer.state_dict())
    assert copy_.return_bound() == 59.0
    buffer.add_batch(
        None, v[None], np.array([0]), np.array([5.0]), None, v[None], np.array([False])
    )
    assert buffer.return_bound() is None  # a positive non-terminal reward: no such bound


def test_bounded_targets_are_clipped() -> None:
    """A target above the bound trains as the bound itself."""
    dqn = DoubleDQN(learner_config(hidden=(8,)), None, 1, N_ACTIONS, seed=0)
    twin = copy.deepcopy(dqn)
    v = torch.zeros(4, 1)

    def batch(reward: float) -> Batch:
        return Batch(
            None,
            v,
            torch.zeros(4, dtype=torch.int64),
            torch.full((4,), reward),
            None,
            v,
            torch.ones(4),
            torch.ones(4),
        )

    assert dqn.update(batch(100.0), target_max=10.0) == twin.update(batch(10.0))
