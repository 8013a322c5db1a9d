#!/usr/bin/env python3
"""Records reference trajectories from Python Gymnasium for the Rust parity tests.

Reference check only, never in the product's path. Needs `pip install "gymnasium[mujoco]==1.4.0"`.
Each episode stores the state right after reset (Gymnasium's reset noise comes from NumPy's
PCG64, so the Rust side starts from the recorded state), random float32 actions, and what each
step returned. Floats are written with repr, so they round-trip exactly.

    python3 scripts/record_parity.py pendulum tests/fixtures/pendulum_v1.json
    python3 scripts/record_parity.py mujoco tests/fixtures/mujoco_v5.json
    python3 scripts/record_parity.py hard tests/fixtures/hard_regions.json
"""
import json
import sys

import gymnasium as gym
import numpy as np


def record_pendulum(episodes=3, steps=205, seed=0):
    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(seed)
    out = []
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        theta, theta_dot = (float(x) for x in env.unwrapped.state)
        rec = {"state": [theta, theta_dot], "actions": [], "obs": [], "rewards": [],
               "terminated": [], "truncated": []}
        for _ in range(steps):
            # Torques beyond the bounds check the clipping too.
            action = rng.uniform(-2.5, 2.5, size=(1,)).astype(np.float32)
            obs, reward, terminated, truncated, _ = env.step(action)
            rec["actions"].append([float(a) for a in action])
            rec["obs"].append([float(o) for o in obs])
            rec["rewards"].append(float(reward))
            rec["terminated"].append(bool(terminated))
            rec["truncated"].append(bool(truncated))
            if terminated or truncated:
                break
        out.append(rec)
    return {"env": "Pendulum-v1", "gymnasium": gym.__version__, "numpy": np.__version__,
            "episodes": out}


MUJOCO_TASKS = {
    "hopper": "Hopper-v5", "walker2d": "Walker2d-v5", "halfcheetah": "HalfCheetah-v5",
    "ant": "Ant-v5", "humanoid": "Humanoid-v5", "invertedpendulum": "InvertedPendulum-v5",
    "inverteddoublependulum": "InvertedDoublePendulum-v5",
}


def record_mujoco(episodes=2, max_steps=300, seed=0):
    """Every MuJoCo task: post-reset qpos/qvel, then random actions until the episode ends or
    `max_steps` (HalfCheetah, which never terminates, runs to its 1000-step truncation)."""
    import mujoco
    tasks = {}
    for name, gym_id in MUJOCO_TASKS.items():
        env = gym.make(gym_id)
        env.action_space.seed(seed)
        steps = 1000 if name == "halfcheetah" else max_steps
        recs = []
        for ep in range(episodes):
            env.reset(seed=seed + ep)
            data = env.unwrapped.data
            rec = {"qpos": data.qpos.tolist(), "qvel": data.qvel.tolist(), "actions": [],
                   "obs": [], "rewards": [], "terminated": [], "truncated": []}
            for _ in range(steps):
                action = env.action_space.sample()
                obs, reward, terminated, truncated, _ = env.step(action)
                rec["actions"].append([float(a) for a in action])
                rec["obs"].append([float(o) for o in obs])
                rec["rewards"].append(float(reward))
                rec["terminated"].append(bool(terminated))
                rec["truncated"].append(bool(truncated))
                if terminated or truncated:
                    break
            recs.append(rec)
        tasks[name] = {"id": gym_id, "episodes": recs}
    return {"gymnasium": gym.__version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "tasks": tasks}


HARD_MULTIPLIERS = {"hopper": 1.65, "walker2d": 1.0, "halfcheetah": 1.0, "ant": 0.5,
                    "humanoid": 20.0, "invertedpendulum": 3.0, "inverteddoublependulum": 3.0}


def record_hard(samples=200_000):
    """The Hard variants' regions as NumPy draws them: the centres of RandomState(123), the
    n-ball radius, and the valid fraction of [0,1]^n by Monte Carlo (RandomState(0) points)."""
    import math
    tasks = {}
    for name, gym_id in MUJOCO_TASKS.items():
        n = gym.make(gym_id).action_space.shape[0]
        centres = np.random.RandomState(123).random_sample((33 * n, n))
        volume = 0.6 / 33 * HARD_MULTIPLIERS[name]
        radius = (volume * math.gamma(n / 2 + 1) / math.pi ** (n / 2)) ** (1 / n)
        points = np.random.RandomState(0).random_sample((samples, n))
        valid = np.zeros(samples, dtype=bool)
        for c in centres:
            valid |= ((points - c) ** 2).sum(axis=1) <= radius ** 2
        tasks[name] = {"dim": n, "first_rows": centres[:3].tolist(), "centre_sum": float(centres.sum()),
                       "radius": radius, "valid_fraction": float(valid.mean()), "samples": samples}
    return {"numpy": np.__version__, "tasks": tasks}


RECORDERS = {"pendulum": record_pendulum, "mujoco": record_mujoco, "hard": record_hard}

if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in RECORDERS:
        sys.exit(f"usage: record_parity.py {{{'|'.join(RECORDERS)}}} OUT.json")
    with open(sys.argv[2], "w") as f:
        json.dump(RECORDERS[sys.argv[1]](), f)
        f.write("\n")
