"""How long does one MiniGrid layout's exact model take to build?

For each env id, over LAYOUTS reset seeds: the layout's reachable states, the seconds to
build its task (`minigrid_task`: the model, by stepping the real env from every state) and
to key every state's observation (`observation_keys(EgoViewEncoder(3))`), and the build
time as a ratio to stepping the real env once per transition (S x 7 `env.step` calls,
observation included, timed in the same run): the baseline a model built by playing each
transition through Gymnasium would cost. Run: ``.venv/bin/python bench/minigrid_models.py``.
"""

from __future__ import annotations

import statistics
import time

import gymnasium as gym

from actionpriors.adapters.minigrid import EgoViewEncoder, minigrid_task

ENV_IDS = (
    "MiniGrid-DoorKey-6x6-v0",
    "MiniGrid-DoorKey-8x8-v0",
    "MiniGrid-SimpleCrossingS9N1-v0",
    "MiniGrid-SimpleCrossingS9N2-v0",
)
LAYOUTS = 5
STEPS = 2000  # real env steps timed for the baseline


def seconds_per_env_step(env_id: str) -> float:
    """The real env's step (with its observation), in seconds, on forward and turn actions."""
    env = gym.make(env_id)
    env.reset(seed=0)
    t = time.perf_counter()
    for i in range(STEPS):
        _, _, terminated, truncated, _ = env.step(i % 3)
        if terminated or truncated:
            env.reset(seed=0)
    return (time.perf_counter() - t) / STEPS


def main() -> None:
    print(f"{'env id':34} {'states':>7} {'model s':>8} {'keys s':>7} {'model / env steps':>18}")
    for env_id in ENV_IDS:
        step = seconds_per_env_step(env_id)
        states, build, keys, ratios = [], [], [], []
        for seed in range(LAYOUTS):
            t = time.perf_counter()
            task = minigrid_task(env_id, seed=seed)
            build.append(time.perf_counter() - t)
            t = time.perf_counter()
            task.observation_keys(EgoViewEncoder(3))
            keys.append(time.perf_counter() - t)
            states.append(len(task.states))
            ratios.append(build[-1] / (len(task.states) * len(task.action_names) * step))
        print(
            f"{env_id:34} {statistics.median(states):7.0f} {statistics.median(build):8.3f}"
            f" {statistics.median(keys):7.3f} {statistics.median(ratios):18.2f}"
        )
    print(f"medians over {LAYOUTS} layouts (reset seeds 0-{LAYOUTS - 1})")


if __name__ == "__main__":
    main()
