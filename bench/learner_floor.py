"""How fast is QLearner.learn_tabular next to a minimal pure-Python Q-learning loop?

The floor loop is the least a tabular learner can do per step (stdlib random, first-index
argmax, no prior, no tie-breaking). The Python learner should reach >= 0.7x its steps/s, the
compiled one (``actionpriors.fastloop``, the ``fast`` extra) >= 5x.
Run: ``.venv/bin/python bench/learner_floor.py``.
"""

from __future__ import annotations

import random
import time

import gymnasium as gym
import numpy as np

import actionpriors.envs  # noqa: F401  (registers the ids)
from actionpriors import fastloop
from actionpriors.encoders import Occupancy8Encoder
from actionpriors.learner import QLearner, QLearnerConfig
from actionpriors.priors import TablePrior, UniformPrior
from actionpriors.schedules import epsilon

EPISODES = 300
REPEATS = 3  # best of: the machine may be shared


def floor_loop(env: gym.Env, config: QLearnerConfig, episodes: int) -> int:
    """Minimal tabular Q-learning on the same table and schedule; returns steps taken."""
    model = env.unwrapped.transition_table()
    ns, rw, term = model.next_state.tolist(), model.reward.tolist(), model.terminal.tolist()
    n_actions = len(ns[0])
    q = [[0.0] * n_actions for _ in ns]
    starts = env.unwrapped.start_cells
    rnd = random.Random(0)
    gamma, lr, limit = config.gamma, config.lr_start, env.unwrapped.max_episode_steps
    steps = 0
    for episode in range(episodes):
        eps = epsilon(config, episode)
        s = starts[rnd.randrange(len(starts))]
        for _ in range(limit):
            qs = q[s]
            a = rnd.randrange(n_actions) if rnd.random() < eps else qs.index(max(qs))
            s2 = ns[s][a]
            r = rw[s][a]
            target = r if term[s2] else r + gamma * max(q[s2])
            qs[a] += lr * (target - qs[a])
            steps += 1
            s = s2
            if term[s2]:
                break
    return steps


def main() -> None:
    config = QLearnerConfig()
    env = gym.make("actionpriors/LatticeMaze-v0", task_seed=1)
    floor = 0.0
    for _ in range(REPEATS):
        t = time.perf_counter()
        n = floor_loop(env, config, EPISODES)
        floor = max(floor, n / (time.perf_counter() - t))
    print(f"floor loop        {floor / 1e6:.2f} M steps/s")
    encoder = Occupancy8Encoder()
    keys = encoder.keys(env.unwrapped.all_observations())
    table = TablePrior.from_counts(keys, np.ones((len(keys), 4)), 1.0)
    loops = [False, True] if fastloop.AVAILABLE else [False]
    for compiled in loops:
        for name, prior in (("uniform prior", UniformPrior(4)), ("table prior", table)):
            learn = QLearner(4, prior, encoder, config, np.random.default_rng(0)).learn_tabular
            learn(env, 1, seed=0, compiled=compiled)  # numba compiles (or loads its cache) here
            rate = 0.0
            for _ in range(REPEATS):
                learn = QLearner(4, prior, encoder, config, np.random.default_rng(0)).learn_tabular
                t = time.perf_counter()
                curve = learn(env, EPISODES, seed=0, compiled=compiled)
                rate = max(rate, curve.steps.sum() / (time.perf_counter() - t))
            loop = "compiled" if compiled else "python"
            print(f"learn_tabular {loop} ({name}) {rate / 1e6:.2f} M steps/s = {rate / floor:.2f}x floor")


if __name__ == "__main__":
    main()
