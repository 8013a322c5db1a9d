#!/usr/bin/env python3
"""CleanRL's JAX TD3, on one CPU thread, as a second speed reference for the Rust TD3.

Ported from CleanRL's `cleanrl/td3_continuous_action_jax.py` (MIT licence, Copyright (c) 2019
CleanRL developers, Costa Huang et al.; https://github.com/vwxyzjn/cleanrl), the JAX twin of the
PyTorch script that `scripts/cleanrl_td3.py` ports, changed in the same ways. The Flax linen
networks (`QNetwork`, `Actor`), the `TrainState` with `target_params`, the jitted
`update_critic` and `update_actor` and the target updates (`optax.incremental_update`) are
CleanRL's, line for line: twin Q networks, target policy smoothing (noise 0.2, clipped to 0.5,
scaled by the action scale, target action clipped to the action bounds), delayed policy and
target updates on the steps with `global_step % policy_frequency == 0` (every 2), Polyak tau
0.005, gamma 0.99, Adam lr 3e-4 for all three optimisers (one per Q network, as CleanRL's JAX
script has), batch 256, 256-256 hidden layers, Gaussian exploration noise 0.1 x max action,
uniform random actions before `learning_starts`, and one gradient update per environment step
while `global_step > learning_starts`.

What was changed, and why (the same changes as in scripts/cleanrl_td3.py):
- gymnasium 0.29's vector env -> gymnasium 1.4.0 (`Hopper-v5` by default instead of
  `Hopper-v4`), seeded through `env.reset(seed=...)` and `env.action_space.seed(...)` as
  CleanRL does; one plain env (with `RecordEpisodeStatistics`) instead of a one-env
  `SyncVectorEnv`, reset by hand when an episode ends, and the batch dimension added by hand
  (`obs[None]`) where CleanRL passes the vector env's batched arrays; the vector env's batched
  `envs.action_space` (used for the actor's action scale/bias and the network-init samples) is
  rebuilt with `gym.vector.utils.batch_space`, which has its own RNG, so as in CleanRL those
  samples leave the seeded single-env action space (the random actions before
  `learning_starts`) alone. The old vector env auto-reset the same way, so the data flow is
  unchanged.
- stable-baselines3's `ReplayBuffer` -> the NumPy ring buffer of scripts/cleanrl_common.py
  (float32 obs, next_obs = the true final observation of an episode also on truncation,
  action, reward, and a done flag that is `terminated` only, as CleanRL's
  `handle_timeout_termination=False` + `real_next_obs` amount to; sampled uniformly with
  replacement by `np.random.randint`, as SB3), returning NumPy arrays, so the `.numpy()` calls
  on SB3's torch tensors are gone and torch is not imported at all.
- tyro/`distutils` argument parsing -> argparse with the flags of scripts/cleanrl_td3.py and
  its defaults: `--total-steps` (default 6000) and `--learning-starts` (default 1000) as a
  short benchmark instead of 1M / 25k; `--flush-denormal` is not offered: XLA's CPU runtime
  already flushes denormals to zero (with jaxlib 0.4.35 a jitted `x * 1.0001` of a float32 1e-40
  gives 0), so this script compares with `scripts/cleanrl_td3.py --flush-denormal`.
- no wandb, tensorboard, video or model saving/upload; episodic returns and the SPS line (every
  1000 steps, as in scripts/cleanrl_td3.py) go to stderr; the per-100-step loss logging, whose
  `.item()` calls only fed tensorboard, is dropped.
- CPU only (`JAX_PLATFORMS=cpu`, plus OMP/MKL/OpenBLAS at 1, defaulted before jax is
  imported; an already set value wins). One core is the caller's to give, by CPU affinity
  (`taskset -c 1 ...`; `savo-bench` runs it on the core it holds itself), and the
  script runs as CleanRL's does. XLA's `--xla_cpu_multi_thread_eigen=false
  intra_op_parallelism_threads=1` is not set: paired on this machine's two cores (2026-12-25)
  it gave 170.4 and 163.2 env steps/s against 188.3 and 158.9 without it, no clear difference.
- timing: JAX dispatches asynchronously, and the first call of each jitted update compiles it.
  The learning clock starts only once both updates have compiled: on the learning steps up to
  the first one that runs `update_actor` (`global_step % policy_frequency == 0`; step 1002 with
  the defaults) the update calls are followed by `jax.block_until_ready`, their wall time is
  reported as `compile_seconds` (the two JIT compiles, plus one ordinary `update_critic`
  with the defaults), and the clock starts after that step. It stops only after
  `jax.block_until_ready` on the final train states, so all dispatched work is inside the
  window.
- at the end, prints exactly one JSON line on stdout: the rate of the learning phase after
  the compile, `learning_steps` = the `total_steps - 1 - warm_step` iterations after that
  warm-up step `warm_step` (each one env step plus one update), e.g.
  {"env": "Hopper-v5", "steps_per_second": 123.4, "learning_steps": 4997, "seconds": 40.5,
   "compile_seconds": 1.9}
  (scripts/cleanrl_td3.py times the `total_steps - learning_starts - 1` iterations from the
  first learning step; torch has no compile to leave out.)

Run it with the venv scripts/cleanrl-venv.sh makes (jax/jaxlib 0.4.35, flax 0.10.2, optax 0.2.4):

    py=$(scripts/cleanrl-venv.sh | tail -n1)
    taskset -c 1 "$py" scripts/cleanrl_td3_jax.py --total-steps 6000 --learning-starts 1000
"""
import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import json  # noqa: E402
import random  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import cleanrl_common  # noqa: E402
import flax  # noqa: E402
import flax.linen as nn  # noqa: E402
import gymnasium as gym  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from flax.training.train_state import TrainState  # noqa: E402


def parse_args():
    return cleanrl_common.parser(__doc__.split("\n")[0]).parse_args()


# ALGO LOGIC: initialize agent here:
class QNetwork(nn.Module):
    @nn.compact
    def __call__(self, x: jnp.ndarray, a: jnp.ndarray):
        x = jnp.concatenate([x, a], -1)
        x = nn.Dense(256)(x)
        x = nn.relu(x)
        x = nn.Dense(256)(x)
        x = nn.relu(x)
        x = nn.Dense(1)(x)
        return x


class Actor(nn.Module):
    action_dim: int
    action_scale: jnp.ndarray
    action_bias: jnp.ndarray

    @nn.compact
    def __call__(self, x):
        x = nn.Dense(256)(x)
        x = nn.relu(x)
        x = nn.Dense(256)(x)
        x = nn.relu(x)
        x = nn.Dense(self.action_dim)(x)
        x = nn.tanh(x)
        x = x * self.action_scale + self.action_bias
        return x


class TrainState(TrainState):
    target_params: flax.core.FrozenDict


def main():
    args = parse_args()
    # The first learning step that also runs update_actor: the end of the JIT warm-up.
    warm_step = (args.learning_starts // args.policy_frequency + 1) * args.policy_frequency
    assert args.total_steps > warm_step + 1, (
        f"--total-steps must exceed {warm_step + 1} (the first learning step with an actor update, + 1)"
    )

    # TRY NOT TO MODIFY: seeding
    random.seed(args.seed)
    np.random.seed(args.seed)
    key = jax.random.PRNGKey(args.seed)
    key, actor_key, qf1_key, qf2_key = jax.random.split(key, 4)

    # env setup (`env` is a single env: its spaces stand in for the vector env's `single_*` ones)
    env = gym.wrappers.RecordEpisodeStatistics(gym.make(args.env_id))
    env.action_space.seed(args.seed)
    assert isinstance(env.action_space, gym.spaces.Box), "only continuous action space is supported"
    low, high = env.action_space.low, env.action_space.high
    # The one-env vector env's batched `envs.action_space` (shape (1, act_dim), its own RNG, so
    # the init samples below leave the seeded `env.action_space` stream alone, as in CleanRL).
    batched_action_space = gym.vector.utils.batch_space(env.action_space, 1)

    max_action = float(env.action_space.high[0])
    rb = cleanrl_common.ReplayBuffer(
        min(args.buffer_size, args.total_steps),  # never more rows than steps: same sampling, less memory
        int(np.prod(env.observation_space.shape)),
        int(np.prod(env.action_space.shape)),
    )

    # TRY NOT TO MODIFY: start the game
    obs, _ = env.reset(seed=args.seed)

    actor = Actor(
        action_dim=np.prod(env.action_space.shape),
        action_scale=jnp.array((batched_action_space.high - batched_action_space.low) / 2.0),
        action_bias=jnp.array((batched_action_space.high + batched_action_space.low) / 2.0),
    )
    actor_state = TrainState.create(
        apply_fn=actor.apply,
        params=actor.init(actor_key, obs[None]),
        target_params=actor.init(actor_key, obs[None]),
        tx=optax.adam(learning_rate=args.learning_rate),
    )
    qf = QNetwork()
    qf1_state = TrainState.create(
        apply_fn=qf.apply,
        params=qf.init(qf1_key, obs[None], batched_action_space.sample()),
        target_params=qf.init(qf1_key, obs[None], batched_action_space.sample()),
        tx=optax.adam(learning_rate=args.learning_rate),
    )
    qf2_state = TrainState.create(
        apply_fn=qf.apply,
        params=qf.init(qf2_key, obs[None], batched_action_space.sample()),
        target_params=qf.init(qf2_key, obs[None], batched_action_space.sample()),
        tx=optax.adam(learning_rate=args.learning_rate),
    )
    actor.apply = jax.jit(actor.apply)
    qf.apply = jax.jit(qf.apply)

    @jax.jit
    def update_critic(
        actor_state: TrainState,
        qf1_state: TrainState,
        qf2_state: TrainState,
        observations: np.ndarray,
        actions: np.ndarray,
        next_observations: np.ndarray,
        rewards: np.ndarray,
        terminations: np.ndarray,
        key: jnp.ndarray,
    ):
        # TODO Maybe pre-generate a lot of random keys
        # also check https://jax.readthedocs.io/en/latest/jax.random.html
        key, noise_key = jax.random.split(key, 2)
        clipped_noise = (
            jnp.clip(
                (jax.random.normal(noise_key, actions.shape) * args.policy_noise),
                -args.noise_clip,
                args.noise_clip,
            )
            * actor.action_scale
        )
        next_state_actions = jnp.clip(
            actor.apply(actor_state.target_params, next_observations) + clipped_noise,
            env.action_space.low,
            env.action_space.high,
        )
        qf1_next_target = qf.apply(qf1_state.target_params, next_observations, next_state_actions).reshape(-1)
        qf2_next_target = qf.apply(qf2_state.target_params, next_observations, next_state_actions).reshape(-1)
        min_qf_next_target = jnp.minimum(qf1_next_target, qf2_next_target)
        next_q_value = (rewards + (1 - terminations) * args.gamma * (min_qf_next_target)).reshape(-1)

        def mse_loss(params):
            qf_a_values = qf.apply(params, observations, actions).squeeze()
            return ((qf_a_values - next_q_value) ** 2).mean(), qf_a_values.mean()

        (qf1_loss_value, qf1_a_values), grads1 = jax.value_and_grad(mse_loss, has_aux=True)(qf1_state.params)
        (qf2_loss_value, qf2_a_values), grads2 = jax.value_and_grad(mse_loss, has_aux=True)(qf2_state.params)
        qf1_state = qf1_state.apply_gradients(grads=grads1)
        qf2_state = qf2_state.apply_gradients(grads=grads2)

        return (qf1_state, qf2_state), (qf1_loss_value, qf2_loss_value), (qf1_a_values, qf2_a_values), key

    @jax.jit
    def update_actor(
        actor_state: TrainState,
        qf1_state: TrainState,
        qf2_state: TrainState,
        observations: np.ndarray,
    ):
        def actor_loss(params):
            return -qf.apply(qf1_state.params, observations, actor.apply(params, observations)).mean()

        actor_loss_value, grads = jax.value_and_grad(actor_loss)(actor_state.params)
        actor_state = actor_state.apply_gradients(grads=grads)
        actor_state = actor_state.replace(
            target_params=optax.incremental_update(actor_state.params, actor_state.target_params, args.tau)
        )

        qf1_state = qf1_state.replace(
            target_params=optax.incremental_update(qf1_state.params, qf1_state.target_params, args.tau)
        )
        qf2_state = qf2_state.replace(
            target_params=optax.incremental_update(qf2_state.params, qf2_state.target_params, args.tau)
        )
        return actor_state, (qf1_state, qf2_state), actor_loss_value

    start_time = time.perf_counter()
    learn_start = None
    compile_seconds = 0.0
    for global_step in range(args.total_steps):
        # ALGO LOGIC: put action logic here
        if global_step < args.learning_starts:
            action = env.action_space.sample()
        else:
            actions = actor.apply(actor_state.params, obs[None])
            action = (
                jax.device_get(actions)[0]
                + np.random.normal(0, max_action * args.exploration_noise, size=env.action_space.shape)
            ).clip(low, high)

        # TRY NOT TO MODIFY: execute the game and log data.
        next_obs, reward, terminated, truncated, info = env.step(action)

        # TRY NOT TO MODIFY: record rewards for plotting purposes
        if "episode" in info:
            print(f"global_step={global_step}, episodic_return={float(info['episode']['r']):.1f}", file=sys.stderr)

        # TRY NOT TO MODIFY: save data to replay buffer; `next_obs` is the true final observation
        # (gymnasium returns it from step() and resets separately), and only `terminated` stops
        # bootstrapping, as CleanRL's `real_next_obs` with handle_timeout_termination=False does.
        rb.add(obs, next_obs, action, reward, terminated)

        # TRY NOT TO MODIFY: CRUCIAL step easy to overlook (old gym's vector env auto-reset here)
        if terminated or truncated:
            obs, _ = env.reset()
        else:
            obs = next_obs

        # ALGO LOGIC: training.
        if global_step > args.learning_starts:
            data = rb.sample(args.batch_size)
            if learn_start is None:
                update_start = time.perf_counter()

            (qf1_state, qf2_state), (qf1_loss_value, qf2_loss_value), (qf1_a_values, qf2_a_values), key = update_critic(
                actor_state,
                qf1_state,
                qf2_state,
                data.observations,
                data.actions,
                data.next_observations,
                data.rewards.flatten(),
                data.dones.flatten(),
                key,
            )

            if global_step % args.policy_frequency == 0:
                actor_state, (qf1_state, qf2_state), actor_loss_value = update_actor(
                    actor_state,
                    qf1_state,
                    qf2_state,
                    data.observations,
                )

            if learn_start is None:
                # JIT warm-up: wait for these updates (the first calls compile), time them apart,
                # and start the learning clock once both update_critic and update_actor have run.
                jax.block_until_ready((actor_state, qf1_state, qf2_state, key))
                compile_seconds += time.perf_counter() - update_start
                if global_step == warm_step:
                    learn_start = time.perf_counter()

            if global_step % 1000 == 0:
                print("SPS:", int(global_step / (time.perf_counter() - start_time)), file=sys.stderr)

    # All dispatched work is inside the timed window.
    jax.block_until_ready((actor_state, qf1_state, qf2_state, key))
    end = time.perf_counter()
    env.close()
    learning_steps = args.total_steps - 1 - warm_step
    seconds = end - learn_start
    print(json.dumps({
        "env": args.env_id,
        "steps_per_second": round(learning_steps / seconds, 1),
        "learning_steps": learning_steps,
        "seconds": round(seconds, 1),
        "compile_seconds": round(compile_seconds, 2),
    }))


if __name__ == "__main__":
    main()
