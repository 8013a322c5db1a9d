#!/usr/bin/env python3
"""Records reference trajectories from Python Gymnasium for the Rust parity tests.

Reference check only, never in the product's path. Needs `pip install "gymnasium[mujoco]==1.4.0"`.
Each episode stores the state right after reset (Gymnasium's reset noise comes from NumPy's
PCG64, so the Rust side starts from the recorded state), random float32 actions, and what each
step returned. Floats are written with repr, so they round-trip exactly.

    python3 scripts/record_parity.py pendulum tests/fixtures/pendulum_v1.json
    python3 scripts/record_parity.py mujoco tests/fixtures/mujoco_v5.json   # + mujoco==3.17.0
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


RECORDERS = {"pendulum": record_pendulum, "mujoco": record_mujoco}

if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in RECORDERS:
        sys.exit(f"usage: record_parity.py {{{'|'.join(RECORDERS)}}} OUT.json")
    with open(sys.argv[2], "w") as f:
        json.dump(RECORDERS[sys.argv[1]](), f)
        f.write("\n")
