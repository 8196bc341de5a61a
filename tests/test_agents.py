"""The agents' bookkeeping: multi-step transitions, the update budget, and the transitions
learned from the groundings that were not running."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest

from hdreprel.agents import (
    Agent,
    Controller,
    DQNAgent,
    HDRePReLAgent,
    Learner,
    LiftedOption,
    MalformedOptionError,
    Step,
    SteppedAgent,
)
from hdreprel.agents.experience import (
    ApplicableGroundings,
    HindsightSubgoals,
    OtherGroundings,
    RunningGroundingOnly,
    RunningOption,
    unseen_failure,
)
from hdreprel.config import DQNConfig, TrainConfig
from hdreprel.knowledge import Option, OptionStatus, load_domain
from hdreprel.learning.dqn import DoubleDQN
from hdreprel.learning.replay import ReplayBuffer
from hdreprel.runs.build import build_agent, make_env


def hdreprel_agent(config: TrainConfig) -> tuple[HDRePReLAgent, Any]:
    """The HDRePReL agent of ``config`` and an environment of its task."""
    env = make_env(config)
    agent = build_agent(config, env)
    assert isinstance(agent, HDRePReLAgent)
    return agent, env


def learner(n_step: int, batch_size: int = 128) -> Learner:
    config = DQNConfig(gamma=0.5, hidden=(8,), n_step=n_step, batch_size=batch_size)
    dqn = DoubleDQN(config, None, 1, 6, seed=0)
    return Learner(dqn, ReplayBuffer(1000, None, 1), False)


def push(lrn: Learner, t: int, reward: float, terminal: bool = False, ends: bool = False) -> None:
    v = np.array([t], dtype=np.float32)
    lrn.store(None, v, t % 6, reward, None, v + 1, terminal, ends)


def stored(lrn: Learner) -> list[tuple[float, float, float, float, float]]:
    n = len(lrn.buffer)
    b = lrn.buffer
    return [
        (
            float(b.stored()["vectors"][i, 0]),
            float(b.stored()["rewards"][i]),
            float(b.stored()["next_vectors"][i, 0]),
            float(b.stored()["dones"][i]),
            float(b.stored()["steps"][i]),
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
    lrn = learner(1, batch_size=4)
    rng = np.random.default_rng(0)
    for t in range(130):
        push(lrn, t, 0.0)
    assert len(lrn.train(0.25, rng)) == 32  # 130 * 0.25 = 32.5: the half carries over
    assert lrn.update_credit == pytest.approx(0.5)
    for t in range(2):
        push(lrn, t, 0.0)
    assert len(lrn.train(0.25, rng)) == 1


class _Actions(gymnasium.Wrapper[Any, Any, Any, Any]):
    """The environment, offering ``n`` actions."""

    def __init__(self, env: gymnasium.Env[Any, Any], n: int) -> None:
        super().__init__(env)
        self.action_space = gymnasium.spaces.Discrete(n)


def _members(protocol: type) -> set[str]:
    return {name for name in vars(protocol) if not name.startswith("_")}


@pytest.mark.parametrize("agent_kind", ["hdreprel", "dqn"])
def test_both_agents_are_agents_with_a_greedy_controller(agent_kind: str) -> None:
    """Every member of the Agent and Controller protocols, on both agents; where a part is
    missing (the baseline's planner) its null value, and nothing asks which agent it is."""
    config = TrainConfig.of(agent=agent_kind)
    env = make_env(config)
    agent = build_agent(config, env)
    assert _members(Agent) >= {"greedy", "state_dict", "untrained", "lifted_options"}
    assert _members(SteppedAgent) >= {"act", "observe", "train", "reset"}
    assert all(hasattr(agent, name) for name in _members(Agent) | _members(SteppedAgent))
    assert isinstance(agent, SteppedAgent)
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    controller = agent.greedy()
    controller.reset(obs, info)
    assert all(hasattr(controller, name) for name in _members(Controller))
    assert agent.untrained == set()
    _, _, vector = controller.policy_input(obs)
    next_obs, reward, terminated, truncated, next_info = env.step(0)
    step = Step(obs, 0, float(reward), next_obs, next_info, terminated, truncated)
    if agent_kind == "dqn":
        assert isinstance(agent, DQNAgent)
        assert agent.domain is None and agent.lifted_options == () and agent.replans is None
        assert controller.plan == () and controller.running is None
        assert controller.replans is None and not controller.gave_up
        literals, latent = controller.read_input(vector, info["facts"])
        assert literals == () and len(latent) == int(agent.grounder is not None)
        assert controller.observe(step) is None
        assert agent.loss_names[0] == "q"
    else:
        assert isinstance(agent, HDRePReLAgent)
        taxi = load_domain("taxi")
        assert agent.domain is not None and agent.domain.name == "taxi"
        assert tuple(map(str, agent.lifted_options)) == taxi.options == ("pick/1", "drop/1")
        assert agent.loss_names[:2] == ("pick", "drop")
        assert controller.plan == taxi.plan(info["facts"], "deliver_all")
        assert controller.running == 0 and controller.replans == 0
        literals, _ = controller.read_input(vector, info["facts"])
        assert literals and all(lit.role or lit.mark is None for lit in literals)
        outcome = controller.observe(step)
        assert outcome is not None and outcome.option == Option("pick", ("p1",))


def test_lifted_option_is_parsed_once_from_name_and_arity() -> None:
    pick = LiftedOption.parse("pick/1")
    assert pick == LiftedOption("pick", 1) == LiftedOption.of(Option("pick", ("p1",)))
    assert str(pick) == "pick/1" == Option("pick", ("p2",)).lifted
    assert LiftedOption.parse("go_to/2").arity == 2 and LiftedOption.parse("noop/0").arity == 0
    for text in ("pick", "pick/", "/1", "pick/x", "pick/01", "pick/1/2", "Pick/1", " pick/1"):
        with pytest.raises(MalformedOptionError, match="not a lifted option") as raised:
            LiftedOption.parse(text)
        assert raised.value.text == text and isinstance(raised.value, ValueError)


@pytest.mark.parametrize("agent_kind", ["hdreprel", "dqn"])
@pytest.mark.parametrize("n_actions", [6, 4])
def test_the_learners_have_one_output_per_action_of_the_environment(
    agent_kind: str, n_actions: int
) -> None:
    """The width of every Q-network is the environment's action count, which no config says."""
    config = TrainConfig.of(agent=agent_kind)
    env = _Actions(make_env(config), n_actions)
    agent = build_agent(config, env)
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    dqn, image, vector = agent.policy_input(obs)
    assert dqn.n_actions == n_actions
    assert dqn.online.linears[-1].out_features == dqn.target.linears[-1].out_features == n_actions
    assert dqn.q_values(image, vector).shape == (n_actions,)


@pytest.mark.parametrize(
    "switches, siblings, sources, saved",
    [
        (
            {},
            ApplicableGroundings,
            [RunningOption, HindsightSubgoals, OtherGroundings],
            {"statuses", "hindsight", "facts", "reach_rewards"},
        ),
        (
            {"all_groundings": False, "hindsight": 0},
            RunningGroundingOnly,
            [RunningOption],
            set(),
        ),
    ],
)
def test_the_switches_choose_the_parts(
    switches: dict[str, Any], siblings: type, sources: list[type], saved: set[str]
) -> None:
    """A switch is a part built once: its source, and its entries in the checkpoint."""
    agent, env = hdreprel_agent(TrainConfig.of(domain="craftworld", task="make_bread", **switches))
    assert isinstance(agent.siblings, siblings)
    assert [type(s) for s in agent.sources] == sources
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    always = {"learners", "groundings", "executor", "grounding"}
    assert set(agent.state_dict()) == always | saved


# The agent at (0, 0) runs go_to(axe); one step right puts it on the hammer.
CRAFT_LAYOUT = {
    "agent": (0, 0),
    "objects": {"axe": [(0, 3)], "hammer": [(0, 1)], "wheat": [(5, 5)]},
}
RIGHT = 3


@pytest.mark.parametrize("all_groundings", [True, False])
def test_a_step_is_learned_by_every_applicable_grounding(all_groundings: bool) -> None:
    config = TrainConfig.of(domain="craftworld", task="make_bread", all_groundings=all_groundings)
    agent, env = hdreprel_agent(config)
    obs, info = env.reset(seed=0, options=CRAFT_LAYOUT)
    agent.reset(obs, info)
    assert agent.grounder is not None
    start = agent.latents.truth  # the agent's cell (0, 0), as the facts give it
    np.testing.assert_array_equal(np.flatnonzero(start), [0, 10])  # row 0, column 0
    assert agent.executor.current == Option("go_to", ("axe",))
    agent.act(obs, 0.0, np.random.default_rng(0))
    next_obs, reward, terminated, truncated, info = env.step(RIGHT)
    agent.observe(Step(obs, RIGHT, float(reward), next_obs, info, terminated, truncated))

    learner = agent.learners["go_to/1"]
    assert learner.new_transitions == 0  # go_to(axe)'s own step waits in its 3-step window
    if not all_groundings:
        assert len(learner.buffer) == 0
        return
    # go_to(hammer) reached its subgoal (R + t_R, terminal); go_to(wheat) moved on (R)
    hammer = agent.abstract_state(Option("go_to", ("hammer",)), obs, start)[1]
    wheat = agent.abstract_state(Option("go_to", ("wheat",)), obs, start)[1]
    b = learner.buffer
    assert len(b) == 2
    got = {
        tuple(b.stored()["vectors"][i]): (
            float(b.stored()["rewards"][i]),
            bool(b.stored()["dones"][i]),
            int(b.stored()["steps"][i]),
        )
        for i in range(2)
    }
    assert got == {
        tuple(hammer): (reward + config.agent.subgoal_reward, True, 1),
        tuple(wheat): (reward, False, 1),
    }
    # they add experience, not updates: only go_to(axe)'s transitions earn update credit
    assert learner.update_credit == 0.0


def test_groundings_change_nothing_where_an_option_has_one() -> None:
    """Taxi with one passenger: the same seed gives the same buffers with and without."""
    buffers = []
    for all_groundings in (True, False):
        config = TrainConfig.of(all_groundings=all_groundings, seed=3)
        agent, env = hdreprel_agent(config)
        rng = np.random.default_rng(3)
        obs, info = env.reset(seed=3)
        agent.reset(obs, info)
        for _ in range(300):
            action = agent.act(obs, 1.0, rng)
            next_obs, reward, terminated, truncated, info = env.step(action)
            agent.observe(Step(obs, action, float(reward), next_obs, info, terminated, truncated))
            obs = next_obs
            if terminated or truncated or agent.gave_up:
                obs, info = env.reset()
                agent.reset(obs, info)
        buffers.append({k: lrn.buffer.state_dict() for k, lrn in agent.learners.items()})
    assert buffers[0].keys() == buffers[1].keys()
    for name in buffers[0]:
        for key, value in buffers[0][name].items():
            np.testing.assert_array_equal(value, buffers[1][name][key], err_msg=f"{name} {key}")


def test_a_failure_the_siblings_input_cannot_see_is_no_experience() -> None:
    image, vector = np.zeros((1, 2, 2), np.float32), np.array([1.0, 0.0], np.float32)
    moved = np.array([0.0, 1.0], np.float32)
    failed, reached, going = (
        OptionStatus(False, False),
        OptionStatus(True, False),
        OptionStatus(False, True),
    )
    assert unseen_failure(failed, (image, vector), (image.copy(), vector.copy()))
    assert unseen_failure(failed, (None, vector), (None, vector.copy()))
    assert not unseen_failure(failed, (image, vector), (image, moved))  # the input shows it
    assert not unseen_failure(failed, (image, vector), (image + 1, vector))
    assert not unseen_failure(reached, (image, vector), (image, vector))
    assert not unseen_failure(going, (image, vector), (image, vector))


def test_a_sibling_that_a_shared_depot_fails_is_not_taught_that_failure() -> None:
    """p1 and p2 wait at G, the taxi on G: picking boards p1 (the lowest-numbered), which
    ends pick(p2) with its input unchanged. Taught, that transition (9.9, terminal) would
    share an input with pick(p2)'s own pickups there (t_R + 9.9): only p1's step is stored."""
    config = TrainConfig.of(task="2")
    agent, env = hdreprel_agent(config)
    layout = {"taxi": (0, 7), "passengers": [("g", "r"), ("g", "y")]}
    obs, info = env.reset(seed=0, options=layout)
    agent.reset(obs, info)
    assert agent.executor.current == Option("pick", ("p1",))
    pick = 4
    agent.act(obs, 0.0, np.random.default_rng(0))  # the step taken is the pick, whatever this says
    next_obs, reward, terminated, truncated, info = env.step(pick)
    assert "in_taxi(p1)" in info["facts"] and "at(p2,g)" in info["facts"]
    agent.observe(Step(obs, pick, float(reward), next_obs, info, terminated, truncated))
    buffer = agent.learners["pick/1"].buffer
    assert len(buffer) == 1  # pick(p1)'s own: reaching its subgoal, terminal
    assert float(buffer.stored()["rewards"][0]) == pytest.approx(
        reward + config.agent.subgoal_reward
    )
    assert bool(buffer.stored()["dones"][0])


def test_hindsight_replays_a_finished_go_to_with_the_target_where_the_agent_went() -> None:
    """Three steps right reach the axe at (0, 3). Each step is replayed with the axe on the
    cells the agent reached from it on (4 goals per step, evenly spread, deduplicated):
    a replayed step earns t_R + R and ends where it reaches the axe's new cell."""
    config = TrainConfig.of(domain="craftworld", task="make_bread", all_groundings=False)
    agent, env = hdreprel_agent(config)
    obs, info = env.reset(seed=0, options=CRAFT_LAYOUT)
    agent.reset(obs, info)
    rng = np.random.default_rng(0)
    for _ in range(3):
        agent.act(obs, 0.0, rng)
        next_obs, reward, terminated, truncated, info = env.step(RIGHT)
        agent.observe(Step(obs, RIGHT, float(reward), next_obs, info, terminated, truncated))
        obs = next_obs
    assert agent.executor.current == Option("pick", ("axe",))
    (hindsight,) = [s for s in agent.sources if isinstance(s, HindsightSubgoals)]
    assert hindsight.segment.steps == []

    b = agent.learners["go_to/1"].buffer
    # the vector: the agent's one-hot row and column, the axe's 3 slots, then every field
    got = set()
    for i in range(len(b)):
        v = b.stored()["vectors"][i]
        agent_cell = (int(v[:10].argmax()), int(v[10:20].argmax()))
        axe = tuple(round(float(x) * 10) - 1 for x in v[20:22])
        np.testing.assert_array_equal(v[44:46], v[20:22])  # the axe's own field moved too
        got.add(
            (
                agent_cell,
                axe,
                float(b.stored()["rewards"][i]),
                bool(b.stored()["dones"][i]),
                int(b.stored()["steps"][i]),
            )
        )
    real = {  # the 3-step window flushed at the subgoal
        ((0, 0), (0, 3), -1 - 0.99 + 29 * 0.99**2, True, 3),
        ((0, 1), (0, 3), -1 + 29 * 0.99, True, 2),
        ((0, 2), (0, 3), 29.0, True, 1),
    }
    replayed = {
        ((0, 0), (0, 1), 29.0, True, 1),
        ((0, 0), (0, 2), -1.0, False, 1),
        ((0, 0), (0, 3), -1.0, False, 1),
        ((0, 1), (0, 2), 29.0, True, 1),
        ((0, 1), (0, 3), -1.0, False, 1),
        ((0, 2), (0, 3), 29.0, True, 1),
    }
    assert len(b) == len(real) + len(replayed)
    assert {(c, a, round(r, 4), d, s) for c, a, r, d, s in got} == {
        (c, a, round(r, 4), d, s) for c, a, r, d, s in real | replayed
    }


@pytest.mark.parametrize("mask_targets", [True, False])
def test_every_source_stores_the_next_states_action_mask(mask_targets: bool) -> None:
    """Three steps right from (0, 0) reach the axe. The running option's transitions, its
    siblings' and the hindsight replays each keep the action mask of the state the step
    led to (the agent's next cell tells which step that was); without masked targets the
    buffer keeps none."""
    config = TrainConfig.of(domain="craftworld", task="make_bread", mask_targets=mask_targets)
    agent, env = hdreprel_agent(config)
    obs, info = env.reset(seed=0, options=CRAFT_LAYOUT)
    agent.reset(obs, info)
    rng = np.random.default_rng(0)
    masks = {}
    for column in (1, 2, 3):
        agent.act(obs, 0.0, rng)
        next_obs, reward, terminated, truncated, info = env.step(RIGHT)
        agent.observe(Step(obs, RIGHT, float(reward), next_obs, info, terminated, truncated))
        masks[(0, column)] = info["action_mask"] != 0
        obs = next_obs
    assert len({m.tobytes() for m in masks.values()}) > 1  # the masks tell the steps apart
    b = agent.learners["go_to/1"].buffer
    assert len(b) > 3  # the own three, the siblings' and the replayed ones
    if not mask_targets:
        assert "next_masks" not in b.stored()
        return
    assert "next_masks" in b.stored()
    for i in range(len(b)):
        v = b.stored()["next_vectors"][i]
        next_cell = (int(v[:10].argmax()), int(v[10:20].argmax()))
        np.testing.assert_array_equal(
            b.stored()["next_masks"][i], masks[next_cell], err_msg=f"row {i}"
        )


def test_the_baseline_stores_the_next_states_action_mask() -> None:
    config = TrainConfig.of(
        domain="craftworld", task="make_bread", agent="dqn", n_step=1, mask_targets=True
    )
    env = make_env(config)
    agent = build_agent(config, env)
    obs, info = env.reset(seed=0, options=CRAFT_LAYOUT)
    agent.reset(obs, info)
    next_obs, reward, terminated, truncated, info = env.step(RIGHT)
    agent.observe(Step(obs, RIGHT, float(reward), next_obs, info, terminated, truncated))
    assert "next_masks" in agent.learner.buffer.stored()
    np.testing.assert_array_equal(
        agent.learner.buffer.stored()["next_masks"][0], info["action_mask"] != 0
    )


def walk_right_to_the_end(agent: HDRePReLAgent, env: Any, obs: Any) -> None:
    """Step right until the task is done, greedily stored as the agent's experience."""
    rng = np.random.default_rng(0)
    terminated = False
    while not terminated:
        agent.act(obs, 0.0, rng)
        obs_next, reward, terminated, truncated, info = env.step(RIGHT)
        agent.observe(Step(obs, RIGHT, float(reward), obs_next, info, terminated, truncated))
        obs = obs_next


def test_where_reaching_the_cell_does_more_hindsight_pays_what_it_paid() -> None:
    """Holding an axe, walking into wheat makes bread and ends the task: the environment
    pays 29, the option t_R + 29. Until go_to(wheat) has once reached its subgoal holding an
    axe, it is not replayed in such states; afterwards a replayed step that reaches the moved
    wheat earns those t_R + 29 too (not t_R - 1, which would teach two values for one input)."""
    config = TrainConfig.of(domain="craftworld", task="make_bread", all_groundings=False)
    agent, env = hdreprel_agent(config)
    layout = {"agent": (0, 0), "objects": {"axe": [(9, 9)], "wheat": [(0, 3)]}, "holding": "axe"}
    rewards = []
    for _ in range(2):
        obs, info = env.reset(seed=0, options=layout)
        agent.reset(obs, info)
        assert agent.executor.current == Option("go_to", ("wheat",))
        b = agent.learners["go_to/1"].buffer if agent.learners else None
        start = 0 if b is None else len(b)
        walk_right_to_the_end(agent, env, obs)
        b = agent.learners["go_to/1"].buffer
        rewards.append(sorted(round(float(r), 2) for r in b.stored()["rewards"][start : len(b)]))
    real = [round(-1 - 0.99 + 59 * 0.99**2, 2), round(-1 + 59 * 0.99, 2), 59.0]
    assert rewards[0] == real  # the 3-step returns of the real steps only
    # then also steps 0 and 1 with the wheat on the next cell (59), step 0 with it two away
    assert rewards[1] == sorted([*real, 59.0, 59.0, -1.0])


def test_a_step_that_cannot_be_replayed_for_its_option_is_replayed_for_a_sibling() -> None:
    """The same walk to the wheat holding an axe, with a hammer far away: go_to(hammer)
    could have run, and is replayed with the hammer where the agent went."""
    config = TrainConfig.of(domain="craftworld", task="make_bread")
    agent, env = hdreprel_agent(config)
    layout = {
        "agent": (0, 0),
        "objects": {"wheat": [(0, 3)], "hammer": [(9, 0)]},
        "holding": "axe",
    }
    obs, info = env.reset(seed=0, options=layout)
    agent.reset(obs, info)
    walk_right_to_the_end(agent, env, obs)
    b = agent.learners["go_to/1"].buffer
    hammer_moved = {
        (
            (
                int(b.stored()["vectors"][i, :10].argmax()),
                int(b.stored()["vectors"][i, 10:20].argmax()),
            ),
            tuple(round(float(x) * 10) - 1 for x in b.stored()["vectors"][i, 20:22]),
            float(b.stored()["rewards"][i]),
            bool(b.stored()["dones"][i]),
        )
        for i in range(len(b))
        if not np.allclose(
            b.stored()["vectors"][i, 20:22], [1.0, 0.1]
        )  # the hammer is not at (9, 0)
    }
    # the wheat-first inputs of go_to(wheat) hold the wheat's (0, 3) in front instead
    hammer_moved = {h for h in hammer_moved if h[1] != (0, 3)}
    assert hammer_moved == {
        ((0, 0), (0, 1), 29.0, True),
        ((0, 0), (0, 2), -1.0, False),
        ((0, 1), (0, 2), 29.0, True),
    }


def test_hindsight_applies_only_where_the_domain_file_allows_it() -> None:
    """Taxi's options end on facts about passengers alone; Craftworld's go_to(tree) target
    steers the agent (a tree blocks it, and a hammer does not always get through: three woods
    block it), so moving it would change the dynamics; pick's beta has no latent cell."""
    for config, options in (
        (TrainConfig(), [Option("pick", ("p1",)), Option("drop", ("p1",))]),
        (
            TrainConfig.of(domain="craftworld", task="break_rock"),
            [Option("go_to", ("tree",)), Option("pick", ("hammer",))],
        ),
    ):
        agent = build_agent(config, make_env(config))
        assert isinstance(agent, HDRePReLAgent)
        assert [agent.hindsight_rule(o) for o in options] == [None, None]
    rock = TrainConfig.of(domain="craftworld", task="break_rock")
    breaker = build_agent(rock, make_env(rock))
    assert isinstance(breaker, HDRePReLAgent)
    rule = breaker.hindsight_rule(Option("go_to", ("rock",)))
    assert rule is not None  # a rock steers nobody who holds a hammer; the image draws it
    assert rule.only == frozenset({"holding(hammer)"})
    assert rule.drawn is not None and rule.drawn.scale == 10
    bread = TrainConfig.of(domain="craftworld", task="make_bread")
    craft = build_agent(bread, make_env(bread))
    assert isinstance(craft, HDRePReLAgent)
    rule = craft.hindsight_rule(Option("go_to", ("wheat",)))
    assert rule is not None
    assert (rule.cell, rule.target) == (slice(0, 2), slice(42, 44))  # wheat's first slot


TYPES = ("rock", "hammer", "tree", "axe", "bread", "wood", "house", "wheat")


def test_go_to_rock_hindsight_replays_only_what_the_environment_produces() -> None:
    """Random walks with a hammer in hand, as break_rock's go_to(rock): once the rock has
    really been broken, steps are replayed with the rock (and its pixel) moved where the
    agent went. Every one-step go_to(rock) transition stored, real or replayed, is then
    checked against the environment: set up the state it says (agent, objects, held tool),
    compare the image and the vector, take its action, compare reward (t_R more on the
    subgoal), end and the next observation (a broken rock is gone) and, where it goes on,
    the next state's action mask (with the hammer in hand, the rock blocks no move)."""
    config = TrainConfig.of(domain="craftworld", task="break_rock", mask_targets=True)
    agent, env = hdreprel_agent(config)
    rng = np.random.default_rng(1)
    layout = {
        "agent": (4, 4),
        # nothing here can turn into an object that go_to's input leaves out (a house, bread)
        "objects": {"rock": [(4, 6)], "axe": [(2, 2)]},
        "holding": "hammer",
    }
    broken = 0
    for episode in range(20):
        obs, info = env.reset(seed=episode, options=layout)
        agent.reset(obs, info)
        for _ in range(60):
            action = agent.act(obs, 1.0, rng)
            next_obs, reward, terminated, truncated, info = env.step(action)
            agent.observe(Step(obs, action, float(reward), next_obs, info, terminated, truncated))
            obs = next_obs
            broken += terminated
            if terminated or truncated or agent.gave_up:
                break
    assert broken > 0
    b = agent.learners["go_to/1"].buffer
    go_to_rock = Option("go_to", ("rock",))
    marks = agent.inputs.marks(go_to_rock)
    n = len(marks)
    # the input holds the rock's slots, then those of the holdable types and the obstacles;
    # the layout has nothing else, so every other entry of the object vector is 0 (absent)
    entries = agent.inputs.entries(go_to_rock)[6:]
    checked = replayed = reached = 0
    for i in range(len(b)):
        v = b.stored()["vectors"][i]
        if not np.array_equal(v[-n:], marks) or b.stored()["steps"][i] != 1:
            continue
        agent_cell = (int(v[:10].argmax()), int(v[10:20].argmax()))
        objects_vector = np.zeros(48, dtype=np.float32)
        objects_vector[entries] = v[26 : 26 + len(entries)]  # after the one-hots and the rock
        objects: dict[str, list[tuple[int, int]]] = {}
        holding = None
        for slot in range(24):
            x = objects_vector[2 * slot : 2 * slot + 2]
            if np.all(x < 0):
                holding = TYPES[slot // 3]
            elif np.all(x > 0):
                cell = tuple(round(float(y) * 10) - 1 for y in x)
                objects.setdefault(TYPES[slot // 3], []).append(cell)  # type: ignore[arg-type]
        replayed += objects["rock"] != [(4, 6)]
        options: dict[str, Any] = {"agent": agent_cell, "objects": objects}
        if holding is not None:
            options["holding"] = holding
        o, _ = env.reset(seed=0, options=options)  # refuses objects sharing a cell
        np.testing.assert_array_equal(o["image"], b.stored()["images"][i] / 2)
        np.testing.assert_array_equal(o["objects"], objects_vector)
        o2, reward, terminated, _, info2 = env.step(int(b.stored()["actions"][i]))
        assert b.stored()["rewards"][i] == pytest.approx(reward + (30.0 if terminated else 0.0))
        assert bool(b.stored()["dones"][i]) == (
            terminated or "holding(hammer)" not in info2["facts"]
        )
        np.testing.assert_array_equal(o2["image"], b.stored()["next_images"][i] / 2)
        if not terminated:
            np.testing.assert_array_equal(
                o2["objects"][entries], b.stored()["next_vectors"][i][26 : 26 + len(entries)]
            )
            assert "next_masks" in b.stored()
            np.testing.assert_array_equal(b.stored()["next_masks"][i], info2["action_mask"] != 0)
        checked += 1
        reached += terminated
    assert replayed > 0 and reached > broken  # replayed ones reach the moved rock too
