//! MuJoCo env steps against the raw simulator and against Python Gymnasium.

use super::timing::rate_of;
use super::{BenchOptions, BenchRow};
use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use savo::env::{Mujoco, Task, VecEnv};
use savo::streams::{self, EnvStream};
use std::time::{Duration, Instant};

/// A MuJoCo task's env steps per second next to the raw simulator (mj_step calls per second /
/// frame skip) and to Python Gymnasium's `env.step` (when `gymnasium[mujoco]` is installed).
pub(super) fn mujoco_rows(task: Task, options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let mut env = Mujoco::vectorized(task, 1)?;
    env.reset(0);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let space = env.action_space().clone();
    let actions: Vec<f32> = (0..1024 * space.dim())
        .map(|i| {
            let j = i % space.dim();
            rng.random_range(space.low[j]..space.high[j])
        })
        .collect();
    // Same actions, same seed: the env loop, then the simulator alone on the very same
    // trajectory (resetting where the env did), timing only the mj_step part.
    let mut done = Vec::with_capacity(actions.len() / space.dim());
    let steps = rate_of(options, 1024, || {
        for a in actions.chunks(space.dim()) {
            let out = env.step(a);
            done.push(out.terminated[0] || out.truncated[0]);
        }
    });
    // The generator `reset(0)` gives the one copy, so that the resets redraw the loop's states.
    let mut resets = streams::env_copy(0, 0, EnvStream::Training);
    let sim = env.copy_mut(0);
    sim.reset_from(&mut resets);
    let mut simulated = Duration::ZERO;
    for (a, done) in actions.chunks(space.dim()).cycle().zip(&done) {
        let start = Instant::now();
        sim.mj_steps(a);
        simulated += start.elapsed();
        if *done {
            sim.reset_from(&mut resets);
        }
    }
    let raw = done.len() as f64 / simulated.as_secs_f64();
    let gym = gymnasium_rate(task, options);
    let name = task.name();
    let mut rows = vec![
        BenchRow::new(
            format!("{name} env.step (savo, one copy)"),
            steps,
            "steps/s",
        )
        .at_least((0.9 * raw).round()),
        BenchRow::new(
            format!("{name} raw simulator (mj_step/s / frame skip, same states)"),
            raw,
            "steps/s",
        ),
        BenchRow::new(format!("{name}: savo / raw simulator"), steps / raw, "x").at_least(0.9),
    ];
    match gym {
        Some(gym) => {
            rows.push(BenchRow::new(
                format!("{name} env.step (Python Gymnasium 1.4.0)"),
                gym,
                "steps/s",
            ));
            rows.push(
                BenchRow::new(format!("{name}: savo / Gymnasium"), steps / gym, "x").at_least(2.0),
            );
        }
        None => println!(
            "{name}: Gymnasium not measured (needs python3 with `pip install \"gymnasium[mujoco]==1.4.0\"`; SAVO_PYTHON picks the interpreter)"
        ),
    }
    Ok(rows)
}

fn gymnasium_rate(task: Task, options: &BenchOptions) -> Option<f64> {
    let id = match task {
        Task::Hopper => "Hopper-v5",
        Task::Humanoid => "Humanoid-v5",
        _ => return None,
    };
    let python = std::env::var("SAVO_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/bench_gymnasium.py");
    let out = std::process::Command::new(python)
        .args([
            script,
            id,
            &options.seconds.to_string(),
            &options.repeats.to_string(),
        ])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    String::from_utf8_lossy(&out.stdout).trim().parse().ok()
}
