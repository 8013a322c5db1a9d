#!/usr/bin/env python3
"""Single-threaded `env.step` rate of a Gymnasium task, for `savo-bench` to compare with.

Reference check only. Needs `pip install "gymnasium[mujoco]==1.4.0"`. Prints one number:
steps per second (median of `repeats` runs of `seconds` each, resets included).

    python3 scripts/bench_gymnasium.py Hopper-v5 2.0 3
"""
import statistics
import sys
import time

import gymnasium as gym
import numpy as np


def rate(env_id, seconds, repeats):
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(1024)]
    rates = []
    for _ in range(repeats):
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            for a in actions:
                _, _, terminated, truncated, _ = env.step(a)
                if terminated or truncated:
                    env.reset()
            n += len(actions)
        rates.append(n / (time.perf_counter() - start))
    return statistics.median(rates)


if __name__ == "__main__":
    env_id, seconds, repeats = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    np.random.seed(0)
    print(f"{rate(env_id, seconds, repeats):.1f}")
