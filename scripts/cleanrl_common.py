"""What scripts/cleanrl_td3.py (PyTorch) and scripts/cleanrl_td3_jax.py (JAX) share: CleanRL's
TD3 arguments, with a short benchmark's defaults, and the NumPy ring buffer that stands in for
stable-baselines3's `ReplayBuffer(handle_timeout_termination=True)`. Each script's header says
what it changed from CleanRL's file and why."""
import argparse

import numpy as np


def parser(description):
    """CleanRL's TD3 arguments (argparse instead of tyro), `--total-steps` 6000 and
    `--learning-starts` 1000 by default instead of 1M / 25K."""
    # fmt: off
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--seed", type=int, default=1,
        help="seed of the experiment")
    p.add_argument("--env-id", type=str, default="Hopper-v5",
        help="the id of the environment")
    p.add_argument("--total-steps", type=int, default=6000,
        help="total timesteps of the experiment")
    p.add_argument("--learning-starts", type=int, default=1000,
        help="timestep to start learning")
    p.add_argument("--learning-rate", type=float, default=3e-4,
        help="the learning rate of the optimizer")
    p.add_argument("--buffer-size", type=int, default=int(1e6),
        help="the replay memory buffer size")
    p.add_argument("--gamma", type=float, default=0.99,
        help="the discount factor gamma")
    p.add_argument("--tau", type=float, default=0.005,
        help="target smoothing coefficient")
    p.add_argument("--batch-size", type=int, default=256,
        help="the batch size of sample from the reply memory")
    p.add_argument("--policy-noise", type=float, default=0.2,
        help="the scale of policy noise")
    p.add_argument("--exploration-noise", type=float, default=0.1,
        help="the scale of exploration noise")
    p.add_argument("--policy-frequency", type=int, default=2,
        help="the frequency of training policy (delayed)")
    p.add_argument("--noise-clip", type=float, default=0.5,
        help="noise clip parameter of the Target Policy Smoothing Regularization")
    # fmt: on
    return p


class ReplayBuffer:
    """float32 storage of obs, next_obs (the true final observation of an episode, also on
    truncation), action, reward and a done flag that is `terminated` only (time-limit
    truncations bootstrap), sampled uniformly with replacement, as SB3's; samples are NumPy."""

    class Samples:
        __slots__ = ("observations", "actions", "next_observations", "dones", "rewards")

    def __init__(self, size, obs_dim, act_dim):
        self.size, self.pos, self.full = size, 0, False
        self.obs = np.zeros((size, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((size, obs_dim), dtype=np.float32)
        self.actions = np.zeros((size, act_dim), dtype=np.float32)
        self.rewards = np.zeros((size, 1), dtype=np.float32)
        self.dones = np.zeros((size, 1), dtype=np.float32)  # terminated only

    def add(self, obs, next_obs, action, reward, terminated):
        self.obs[self.pos] = obs
        self.next_obs[self.pos] = next_obs
        self.actions[self.pos] = action
        self.rewards[self.pos] = reward
        self.dones[self.pos] = float(terminated)
        self.pos += 1
        if self.pos == self.size:
            self.full, self.pos = True, 0

    def sample(self, batch_size):
        upper = self.size if self.full else self.pos
        idx = np.random.randint(0, upper, size=batch_size)  # uniform, with replacement (as SB3)
        s = ReplayBuffer.Samples()
        s.observations = self.obs[idx]
        s.actions = self.actions[idx]
        s.next_observations = self.next_obs[idx]
        s.dones = self.dones[idx]
        s.rewards = self.rewards[idx]
        return s
