"""The agents' bookkeeping: multi-step transitions and the update budget."""

from __future__ import annotations

import numpy as np
import pytest

from hdreprel.agents import _Learner
from hdreprel.config import TrainConfig
from hdreprel.dqn import DoubleDQN, DQNConfig
from hdreprel.replay import ReplayBuffer


def learner(n_step: int) -> _Learner:
    dqn = DoubleDQN(DQNConfig(gamma=0.5, hidden=(8,)), None, 1, seed=0)
    return _Learner(dqn, ReplayBuffer(1000, None, 1), False, n_step)


def push(lrn: _Learner, t: int, reward: float, terminal: bool = False, ends: bool = False) -> None:
    v = np.array([t], dtype=np.float32)
    lrn.store(None, v, t % 6, reward, None, v + 1, terminal, ends)


def stored(lrn: _Learner) -> list[tuple[float, float, float, float, float]]:
    n = len(lrn.buffer)
    b = lrn.buffer
    return [
        (
            float(b._vectors[i, 0]),
            float(b._rewards[i]),
            float(b._next_vectors[i, 0]),
            float(b._dones[i]),
            float(b._steps[i]),
        )
        for i in range(n)
    ]


def test_three_step_returns() -> None:
    lrn = learner(3)
    for t, r in enumerate([1.0, 2.0, 4.0, 8.0]):
        push(lrn, t, r)
    # gamma 0.5: 1 + 0.5*2 + 0.25*4 = 3 from state 0 to state 3; 2 + 2 + 2 = 6 from 1 to 4
    assert stored(lrn) == [(0, 3.0, 3, 0, 3), (1, 6.0, 4, 0, 3)]
    assert lrn.new_transitions == 2


def test_terminal_flushes_with_shorter_horizons() -> None:
    lrn = learner(3)
    push(lrn, 0, 1.0)
    push(lrn, 1, 2.0, terminal=True)
    assert stored(lrn) == [(0, 2.0, 2, 1, 2), (1, 2.0, 2, 1, 1)]
    assert lrn.window == []


def test_cut_off_trajectory_bootstraps() -> None:
    lrn = learner(3)
    push(lrn, 0, 1.0)
    push(lrn, 1, 2.0, ends=True)  # option timed out: not terminal, bootstrap from state 2
    assert stored(lrn) == [(0, 2.0, 2, 0, 2), (1, 2.0, 2, 0, 1)]


def test_one_step_is_plain_dqn() -> None:
    lrn = learner(1)
    push(lrn, 0, 1.0)
    push(lrn, 1, 2.0)
    assert stored(lrn) == [(0, 1.0, 1, 0, 1), (1, 2.0, 2, 0, 1)]


def test_update_budget_follows_new_transitions() -> None:
    lrn = learner(1)
    config = TrainConfig(updates_per_step=0.25, learning_starts=128, batch_size=4, buffer_size=200)
    rng = np.random.default_rng(0)
    for t in range(130):
        push(lrn, t, 0.0)
    assert len(lrn.train(config, rng)) == 32  # 130 * 0.25 = 32.5: the half carries over
    assert lrn.update_credit == pytest.approx(0.5)
    for t in range(2):
        push(lrn, t, 0.0)
    assert len(lrn.train(config, rng)) == 1
