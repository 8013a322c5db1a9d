#!/usr/bin/env python3
"""CleanRL's TD3, on one CPU thread, as a speed reference for the Rust TD3.

Ported from CleanRL's `cleanrl/td3_continuous_action.py` as on GitHub in 2025 (MIT licence,
Copyright (c) 2019 CleanRL developers, Costa Huang et al.; https://github.com/vwxyzjn/cleanrl).
The networks
(`QNetwork`, `Actor`) and the update math are CleanRL's, line for line: twin Q networks, target
policy smoothing (noise 0.2, clipped to 0.5, scaled by the action scale, target action clamped
to the action bounds), delayed policy and target updates every 2 steps, Polyak tau 0.005,
gamma 0.99, Adam lr 3e-4 for both optimisers, batch 256, 256-256 hidden layers, Gaussian
exploration noise 0.1 x action scale, uniform random actions before `learning_starts`, and one
gradient update per environment step while `global_step > learning_starts`.

What was changed, and why:
- old `gym` + `env.seed()` -> gymnasium 1.4.0 (`Hopper-v5` by default instead of `Hopper-v4`),
  seeded through `env.reset(seed=...)`; one plain env (with `RecordEpisodeStatistics`) instead of
  a one-env `SyncVectorEnv`, reset by hand when an episode ends, and the batch dimension added
  by hand. Old gym's vector env auto-reset the same way, so the data flow is unchanged.
- stable-baselines3's `ReplayBuffer` -> a small NumPy ring buffer (`scripts/cleanrl_common.py`, with the
  arguments, shared with the JAX port) with the same behaviour as
  SB3's with `handle_timeout_termination=True`: float32 storage of obs, next_obs (the true
  final observation of an episode, also on truncation), action, reward and a done flag that is
  `terminated` only (time-limit truncations bootstrap), sampled uniformly with replacement.
- tyro/`distutils` argument parsing -> argparse, with `--total-steps` (default 6000) and
  `--learning-starts` (default 1000) as a short benchmark instead of 1M / 25k.
- no wandb, tensorboard or video; episodic returns go to stderr.
- CPU forced (`torch.set_num_threads(1)`, no CUDA); the per-100-step loss logging, whose
  `.item()` calls only fed tensorboard, is dropped.
- at the end, prints exactly one JSON line on stdout: the rate of the learning phase only
  (the `total_steps - learning_starts - 1` iterations with `global_step > learning_starts`, each
  one env step plus one update), e.g.
  {"env": "Hopper-v5", "steps_per_second": 123.4, "learning_steps": 4999, "seconds": 40.5}

Run on one thread (the environment variables stop OpenMP/MKL from starting a thread pool before
`torch.set_num_threads` is reached; the script also defaults them to 1):

    py=$(scripts/cleanrl-venv.sh | tail -n1)
    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "$py" scripts/cleanrl_td3.py --total-steps 6000 --learning-starts 1000
"""
import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import json  # noqa: E402
import random  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import cleanrl_common  # noqa: E402
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402
import torch.optim as optim  # noqa: E402


def parse_args():
    parser = cleanrl_common.parser(__doc__.split("\n")[0])
    parser.add_argument("--flush-denormal", action="store_true",
        help="torch.set_flush_denormal(True), as savo's flush_denormals (not CleanRL's default)")
    return parser.parse_args()


def sample(rb, batch_size):
    """A batch of the shared ring buffer as torch tensors (SB3's samples are tensors)."""
    s = rb.sample(batch_size)
    for name in s.__slots__:
        setattr(s, name, torch.from_numpy(getattr(s, name)))
    return s


# ALGO LOGIC: initialize agent here (CleanRL's classes; `env` is a single env, so its
# observation/action spaces stand in for the vector env's `single_*` spaces).
class QNetwork(nn.Module):
    def __init__(self, env):
        super().__init__()
        self.fc1 = nn.Linear(np.array(env.observation_space.shape).prod() + np.prod(env.action_space.shape), 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc3 = nn.Linear(256, 1)

    def forward(self, x, a):
        x = torch.cat([x, a], 1)
        x = F.relu(self.fc1(x))
        x = F.relu(self.fc2(x))
        x = self.fc3(x)
        return x


class Actor(nn.Module):
    def __init__(self, env):
        super().__init__()
        self.fc1 = nn.Linear(np.array(env.observation_space.shape).prod(), 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc_mu = nn.Linear(256, np.prod(env.action_space.shape))
        # action rescaling
        self.register_buffer(
            "action_scale", torch.tensor((env.action_space.high - env.action_space.low) / 2.0, dtype=torch.float32)
        )
        self.register_buffer(
            "action_bias", torch.tensor((env.action_space.high + env.action_space.low) / 2.0, dtype=torch.float32)
        )

    def forward(self, x):
        x = F.relu(self.fc1(x))
        x = F.relu(self.fc2(x))
        x = torch.tanh(self.fc_mu(x))
        return x * self.action_scale + self.action_bias


def main():
    args = parse_args()
    assert args.total_steps > args.learning_starts + 1, "--total-steps must exceed --learning-starts + 1"
    torch.set_num_threads(1)
    if args.flush_denormal:
        torch.set_flush_denormal(True)
    torch.set_num_interop_threads(1)

    # TRY NOT TO MODIFY: seeding
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = True

    device = torch.device("cpu")

    # env setup
    env = gym.wrappers.RecordEpisodeStatistics(gym.make(args.env_id))
    env.action_space.seed(args.seed)
    env.observation_space.seed(args.seed)
    assert isinstance(env.action_space, gym.spaces.Box), "only continuous action space is supported"
    low, high = env.action_space.low, env.action_space.high

    actor = Actor(env).to(device)
    qf1 = QNetwork(env).to(device)
    qf2 = QNetwork(env).to(device)
    qf1_target = QNetwork(env).to(device)
    qf2_target = QNetwork(env).to(device)
    target_actor = Actor(env).to(device)
    target_actor.load_state_dict(actor.state_dict())
    qf1_target.load_state_dict(qf1.state_dict())
    qf2_target.load_state_dict(qf2.state_dict())
    q_optimizer = optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=args.learning_rate)
    actor_optimizer = optim.Adam(list(actor.parameters()), lr=args.learning_rate)

    rb = cleanrl_common.ReplayBuffer(
        min(args.buffer_size, args.total_steps),  # never more rows than steps: same sampling, less memory
        int(np.prod(env.observation_space.shape)),
        int(np.prod(env.action_space.shape)),
    )
    start_time = time.perf_counter()
    learn_start = None

    # TRY NOT TO MODIFY: start the game
    obs, _ = env.reset(seed=args.seed)
    for global_step in range(args.total_steps):
        if global_step == args.learning_starts + 1:
            learn_start = time.perf_counter()  # learning phase: every step from here does one update
        # ALGO LOGIC: put action logic here
        if global_step < args.learning_starts:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                actions = actor(torch.Tensor(obs[None]).to(device))
                actions += torch.normal(0, actor.action_scale * args.exploration_noise)
                action = actions.cpu().numpy().clip(low, high)[0]

        # TRY NOT TO MODIFY: execute the game and log data.
        next_obs, reward, terminated, truncated, info = env.step(action)

        # TRY NOT TO MODIFY: record rewards for plotting purposes
        if "episode" in info:
            print(f"global_step={global_step}, episodic_return={float(info['episode']['r']):.1f}", file=sys.stderr)

        # TRY NOT TO MODIFY: save data to reply buffer; `next_obs` is the true final observation
        # (gymnasium returns it from step() and resets separately), and only `terminated` stops
        # bootstrapping, as SB3's handle_timeout_termination=True does.
        rb.add(obs, next_obs, action, reward, terminated)

        # TRY NOT TO MODIFY: CRUCIAL step easy to overlook (old gym's vector env auto-reset here)
        if terminated or truncated:
            obs, _ = env.reset()
        else:
            obs = next_obs

        # ALGO LOGIC: training.
        if global_step > args.learning_starts:
            data = sample(rb, args.batch_size)
            with torch.no_grad():
                clipped_noise = (torch.randn_like(data.actions, device=device) * args.policy_noise).clamp(
                    -args.noise_clip, args.noise_clip
                ) * target_actor.action_scale

                next_state_actions = (target_actor(data.next_observations) + clipped_noise).clamp(
                    float(low[0]), float(high[0])
                )
                qf1_next_target = qf1_target(data.next_observations, next_state_actions)
                qf2_next_target = qf2_target(data.next_observations, next_state_actions)
                min_qf_next_target = torch.min(qf1_next_target, qf2_next_target)
                next_q_value = data.rewards.flatten() + (1 - data.dones.flatten()) * args.gamma * (min_qf_next_target).view(-1)

            qf1_a_values = qf1(data.observations, data.actions).view(-1)
            qf2_a_values = qf2(data.observations, data.actions).view(-1)
            qf1_loss = F.mse_loss(qf1_a_values, next_q_value)
            qf2_loss = F.mse_loss(qf2_a_values, next_q_value)
            qf_loss = qf1_loss + qf2_loss

            # optimize the model
            q_optimizer.zero_grad()
            qf_loss.backward()
            q_optimizer.step()

            if global_step % args.policy_frequency == 0:
                actor_loss = -qf1(data.observations, actor(data.observations)).mean()
                actor_optimizer.zero_grad()
                actor_loss.backward()
                actor_optimizer.step()

                # update the target network
                for param, target_param in zip(actor.parameters(), target_actor.parameters()):
                    target_param.data.copy_(args.tau * param.data + (1 - args.tau) * target_param.data)
                for param, target_param in zip(qf1.parameters(), qf1_target.parameters()):
                    target_param.data.copy_(args.tau * param.data + (1 - args.tau) * target_param.data)
                for param, target_param in zip(qf2.parameters(), qf2_target.parameters()):
                    target_param.data.copy_(args.tau * param.data + (1 - args.tau) * target_param.data)

            if global_step % 1000 == 0:
                print("SPS:", int(global_step / (time.perf_counter() - start_time)), file=sys.stderr)

    end = time.perf_counter()
    env.close()
    learning_steps = args.total_steps - (args.learning_starts + 1)
    seconds = end - learn_start
    print(json.dumps({
        "env": args.env_id,
        "steps_per_second": round(learning_steps / seconds, 1),
        "learning_steps": learning_steps,
        "seconds": round(seconds, 1),
    }))


if __name__ == "__main__":
    main()
