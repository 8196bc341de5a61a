"""HDRePReL learns: a small, real training run on taxi task 1 with a fixed seed.

Full task success takes 30K-35K environment steps (about four minutes here; see README,
"Results"); within the suite's budget of two minutes the run gets 15K steps, enough for the
first option's learner to learn to reach its subgoal: the greedy pick(p1) policy, which never
boards its passenger before training, boards it in a clear share of the evaluation episodes
after it (60% measured with the default config; the test asks for 20%).
"""

from __future__ import annotations

from pathlib import Path

from hdreprel.agents import HDRePReLAgent, greedy_actions
from hdreprel.config import TrainConfig
from hdreprel.train import EVAL_SEED_BASE, build_agent, load_run, make_env, seed_everything, train

CONFIG = TrainConfig(
    steps=15_000,
    seed=0,
    epsilon_decay_steps=8_000,
    eval_every=15_000,
    eval_episodes=5,
    checkpoint_every=15_000,
)
EPISODES = 20


def pick_success(agent: HDRePReLAgent, steps: int = 60) -> float:
    """How often the greedy policy's first option, pick(p1), boards p1 within ``steps``."""
    env = make_env(CONFIG)
    boarded = 0
    for i in range(EPISODES):
        obs, info = env.reset(seed=EVAL_SEED_BASE + i)
        controller = agent.greedy()
        controller.reset(obs, info)
        for _ in range(steps):
            dqn, image, vector = controller.policy_input(obs)
            action = int(greedy_actions(dqn, [image], [vector])[0])
            next_obs, reward, terminated, truncated, info = env.step(action)
            controller.observe(obs, action, float(reward), next_obs, info, terminated, truncated)
            obs = next_obs
            if "in_taxi(p1)" in info["facts"] or terminated:
                boarded += 1
                break
    return boarded / EPISODES


def test_hdreprel_learns_to_reach_its_first_subgoal(tmp_path: Path) -> None:
    seed_everything(CONFIG.seed)
    untrained = build_agent(CONFIG, make_env(CONFIG))
    assert isinstance(untrained, HDRePReLAgent)
    before = pick_success(untrained)
    train(CONFIG, tmp_path / "run", progress=False)
    _, trained, _, _ = load_run(tmp_path / "run", 1)
    assert isinstance(trained, HDRePReLAgent)
    after = pick_success(trained)
    assert before <= 0.05
    assert after >= 0.2, f"greedy pick(p1) boarded in {after:.0%} of episodes after training"
