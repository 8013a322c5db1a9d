//! `savo-sweep bench`: throughput of the hot paths, single-threaded, with the targets beside them.
//!
//! Each measurement is repeated and the median printed (noise between runs here is ~15%).

use crate::agent::{self, AgentContext};
use crate::checkpoint::{Checkpoint, CheckpointError};
use crate::config::{Checked, TrainConfig};
use crate::env::{self, ActionSet, Mujoco, Task, VecEnv};
use crate::nn::{Compute, DeviceKind};
use crate::replay::ReplayBuffer;
use crate::streams::{self, EnvStream};
use crate::train::{EvalRecord, JobSpec, Recorder, WriteBody, train};
use anyhow::{Context, Result, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Map, json};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Seconds per measurement.
    pub seconds: f64,
    pub repeats: usize,
    pub device: DeviceKind,
    /// Run only the groups whose name contains one of these (all when empty).
    pub only: Vec<String>,
}

/// The groups of rows, by name, for `--only`.
pub const GROUPS: &[&str] = &[
    "updates",
    "pendulum",
    "mujoco",
    "knn",
    "methods",
    "discrete",
    "checkpoint",
    "e2e",
];

/// One printed row.
#[derive(Debug, Clone)]
pub struct BenchRow {
    pub name: String,
    pub rate: f64,
    pub unit: &'static str,
    pub target: Option<Target>,
}

/// What a row should reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    AtLeast(f64),
    /// For ratios of cost, where less is better.
    AtMost(f64),
}

impl BenchRow {
    pub fn new(name: impl Into<String>, rate: f64, unit: &'static str) -> Self {
        Self {
            name: name.into(),
            rate,
            unit,
            target: None,
        }
    }

    pub fn at_least(mut self, target: f64) -> Self {
        self.target = Some(Target::AtLeast(target));
        self
    }

    pub fn at_most(mut self, target: f64) -> Self {
        self.target = Some(Target::AtMost(target));
        self
    }
}

impl std::fmt::Display for BenchRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let decimals = match self.unit {
            "recall" => 3,
            "x" => 2,
            _ => 1,
        };
        write!(
            f,
            "{:<60} {:>10.*} {}",
            self.name, decimals, self.rate, self.unit
        )?;
        match self.target {
            Some(Target::AtLeast(t)) => {
                let verdict = if self.rate >= t { "ok" } else { "BELOW TARGET" };
                write!(f, "   (target >= {t}: {verdict})")
            }
            Some(Target::AtMost(t)) => {
                let verdict = if self.rate <= t { "ok" } else { "ABOVE TARGET" };
                write!(f, "   (target <= {t}: {verdict})")
            }
            None => Ok(()),
        }
    }
}

/// Runs every benchmark, printing each row as it completes.
pub fn run(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    single.install(|| {
        let mut rows = Vec::new();
        let mut emit = |row: BenchRow| {
            println!("{row}");
            rows.push(row);
        };
        let wanted = |group: &str| {
            options.only.is_empty() || options.only.iter().any(|o| group.contains(o.as_str()))
        };
        if wanted("updates") {
            // HalfCheetah's dimensions (17 observations, 6 actions).
            let rate = updates("td3", 1, &[400, 300], options)?;
            emit(
                BenchRow::new("td3 update, 400-300 nets, batch 256", rate, "updates/s")
                    .at_least(70.0),
            );
            let rate = updates("td3", 1, &[64, 32], options)?;
            emit(
                BenchRow::new("td3 update, 64-32 nets, batch 256", rate, "updates/s")
                    .at_least(800.0),
            );
            let mut savo = Vec::new();
            for k in [1, 3, 5] {
                let rate = updates("savo", k, &[256, 256], options)?;
                let name = format!("savo update, K = {k}, 256-256 nets, batch 256");
                emit(BenchRow::new(name, rate, "updates/s"));
                savo.push(rate);
            }
            // Over the `td3` agent's own update at the same nets (SAVO's K = 1 path gives the
            // same numbers, not necessarily at the same speed).
            let td3 = updates("td3", 1, &[256, 256], options)?;
            emit(BenchRow::new(
                "td3 update, 256-256 nets, batch 256",
                td3,
                "updates/s",
            ));
            let name = "savo K = 3 update, cost over td3's (256-256)";
            emit(BenchRow::new(name, td3 / savo[1], "x").at_most(2.5));
        }
        if wanted("pendulum") {
            emit(env_steps(options));
            let td3 = end_to_end("td3", 1, options)?;
            emit(td3.clone());
            let savo = end_to_end("savo", 3, options)?;
            emit(savo.clone());
            let name = "pendulum savo K = 3 end to end, cost over td3's";
            emit(BenchRow::new(name, td3.rate / savo.rate, "x").at_most(3.0));
        }
        if wanted("mujoco") {
            for task in [Task::Hopper, Task::Humanoid] {
                for row in mujoco_rows(task, options)? {
                    emit(row);
                }
            }
        }
        if wanted("knn") {
            for row in knn_rows(options)? {
                emit(row);
            }
            for items in ["recsim-100k", "recsim-500k"] {
                for row in ivf_rows(items, options)? {
                    emit(row);
                }
            }
        }
        if wanted("methods") {
            for method in agent::names() {
                let k = if method == "td3" { 1 } else { 3 };
                let name = format!("{method} update, K = {k}, 256-256 nets, batch 256");
                let rate = updates(method, k, &[256, 256], options)?;
                emit(BenchRow::new(name, rate, "updates/s"));
                emit(end_to_end(method, k, options)?);
            }
        }
        if wanted("discrete") {
            for row in discrete_rows(options)? {
                emit(row);
            }
        }
        if wanted("e2e") {
            for row in side_by_side(options)? {
                emit(row);
            }
        }
        if wanted("checkpoint") {
            for row in checkpoint_rows(options)? {
                emit(row);
            }
        }
        Ok(rows)
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Gradient updates per second (one critic step each, actors every second), batch 256.
fn updates(method: &str, list_len: usize, hidden: &[usize], options: &BenchOptions) -> Result<f64> {
    let (obs_dim, act_dim, batch) = (17, 6, 256);
    let config = TrainConfig {
        actor_hidden: hidden.to_vec(),
        critic_hidden: hidden.to_vec(),
        batch_size: batch,
        list_len,
        ..TrainConfig::default()
    }
    .check()?;
    let mut agent = agent::make(
        method,
        AgentContext {
            config: &config,
            obs_dim,
            act_dim,
            compute: Compute::new(options.device)?,
            seed: 0,
            action_set: None,
        },
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut replay = ReplayBuffer::new(20_000, obs_dim, act_dim, agent.replay_extras());
    for _ in 0..20_000 {
        let o: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f32> = (0..act_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let extras = agent.warmup_extras(&a);
        replay.push(&o, &a, rng.random_range(-1.0..1.0), &o, false, &extras);
    }
    let batches: Vec<_> = (0..64).map(|_| replay.sample(batch, &mut rng)).collect();
    for b in batches.iter().take(10) {
        agent.update(b);
    }
    let rates = (0..options.repeats)
        .map(|_| {
            let (start, mut n) = (Instant::now(), 0usize);
            while start.elapsed() < Duration::from_secs_f64(options.seconds) {
                agent.update(&batches[n % batches.len()]);
                n += 1;
            }
            agent.diagnostics(); // waits for queued work on asynchronous devices
            n as f64 / start.elapsed().as_secs_f64()
        })
        .collect();
    Ok(median(rates))
}

/// Raw Pendulum-v1 steps per second (one copy, random actions).
fn env_steps(options: &BenchOptions) -> BenchRow {
    let mut env = env::make("pendulum", &Checked::default(), 1).expect("pendulum builds");
    env.reset(0);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let actions: Vec<f32> = (0..1024).map(|_| rng.random_range(-2.0..2.0)).collect();
    let rates = (0..options.repeats)
        .map(|_| {
            let (start, mut n) = (Instant::now(), 0usize);
            while start.elapsed() < Duration::from_secs_f64(options.seconds) {
                for a in actions.chunks(1) {
                    std::hint::black_box(env.step(a));
                }
                n += actions.len();
            }
            n as f64 / start.elapsed().as_secs_f64()
        })
        .collect();
    BenchRow::new("pendulum env.step, raw", median(rates), "steps/s")
}

/// Whole training loop on Pendulum (64-32 nets, one update per step, evaluation included).
fn end_to_end(method: &str, list_len: usize, options: &BenchOptions) -> Result<BenchRow> {
    let overrides: Map<String, serde_json::Value> = [
        ("total_steps", json!(4_000)),
        ("eval_every", json!(2_000)),
        ("warmup_steps", json!(1_000)),
        ("actor_hidden", json!([64, 32])),
        ("critic_hidden", json!([64, 32])),
        ("list_len", json!(list_len)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let job = JobSpec::resolve(method, "pendulum", 0, &overrides)?;
    let rates = (0..options.repeats)
        .map(|_| {
            let mut curve: Vec<EvalRecord> = Vec::new();
            train(&job, options.device, &mut curve)?
                .finished()
                .map(|s| s.steps_per_second)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(BenchRow::new(
        format!("pendulum {method} training, end to end (64-32, K = {list_len})"),
        median(rates),
        "env steps/s",
    ))
}

/// Wall seconds of `job` from its evaluation at env step `from` to the one at `to`, over up to
/// two runs.
fn timed_runs(job: &JobSpec, options: &BenchOptions, from: u64, to: u64) -> Result<Vec<f64>> {
    (0..options.repeats.min(2))
        .map(|_| {
            let mut curve: Vec<EvalRecord> = Vec::new();
            train(job, options.device, &mut curve)?;
            let at = |step: u64| {
                curve
                    .iter()
                    .find(|r| r.step >= step)
                    .map_or(0.0, |r| r.wall_seconds)
            };
            Ok(at(to) - at(from))
        })
        .collect()
}

/// Rate of `f` in calls per second: the median of `repeats` runs of `seconds`.
fn rate_of(options: &BenchOptions, per_call: usize, mut f: impl FnMut()) -> f64 {
    median(
        (0..options.repeats)
            .map(|_| one_rate(options, per_call, &mut f))
            .collect(),
    )
}

/// The rates of `base` and `other` measured back to back in every repeat, in alternating
/// order, so that the machine's drift cancels out of their ratio: the median rate of each and
/// the median of the repeats' ratios (other / base).
fn paired_rates(
    options: &BenchOptions,
    per_call: usize,
    mut base: impl FnMut(),
    mut other: impl FnMut(),
) -> (f64, f64, f64) {
    let pairs: Vec<(f64, f64)> = (0..options.repeats)
        .map(|repeat| {
            if repeat % 2 == 0 {
                let a = one_rate(options, per_call, &mut base);
                (a, one_rate(options, per_call, &mut other))
            } else {
                let b = one_rate(options, per_call, &mut other);
                (one_rate(options, per_call, &mut base), b)
            }
        })
        .collect();
    (
        median(pairs.iter().map(|p| p.0).collect()),
        median(pairs.iter().map(|p| p.1).collect()),
        median(pairs.iter().map(|p| p.1 / p.0).collect()),
    )
}

/// Calls per second of `f` over one run of `seconds`.
fn one_rate(options: &BenchOptions, per_call: usize, f: &mut impl FnMut()) -> f64 {
    let (start, mut n) = (Instant::now(), 0usize);
    while start.elapsed() < Duration::from_secs_f64(options.seconds) {
        f();
        n += per_call;
    }
    n as f64 / start.elapsed().as_secs_f64()
}

/// A MuJoCo task's env steps per second next to the raw simulator (mj_step calls per second /
/// frame skip) and to Python Gymnasium's `env.step` (when `gymnasium[mujoco]` is installed).
fn mujoco_rows(task: Task, options: &BenchOptions) -> Result<Vec<BenchRow>> {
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

/// Exact 1-NN queries per second over 500K items x 45 dimensions (RecSim-500k's size), in
/// batches of 256 proposals: one thread, then every core.
fn knn_rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let (items, dim, batch) = (500_000, 45, 256);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let set = ActionSet::new(
        (0..items * dim)
            .map(|_| rng.random_range(-1.0..=1.0))
            .collect(),
        dim,
    );
    let queries: Vec<f32> = (0..batch * dim)
        .map(|_| rng.random_range(-1.0..=1.0))
        .collect();
    let mut query = || {
        std::hint::black_box(set.nearest(&queries, 1));
    };
    let single = rate_of(options, batch, &mut query);
    let all = rayon::ThreadPoolBuilder::new().build()?;
    let threads = all.current_num_threads();
    let parallel = all.install(|| rate_of(options, batch, &mut query));
    Ok(vec![
        BenchRow::new(
            format!("1-NN, {items} x {dim} items, one thread"),
            single,
            "queries/s",
        ),
        BenchRow::new(
            format!("1-NN, {items} x {dim} items, {threads} threads"),
            parallel,
            "queries/s",
        )
        .at_least(2000.0),
    ])
}

/// Seconds per 1K training steps (act, env step, one update) of td3 and savo (K = 3) on RecSim
/// at 10K, 100K and 500K items with the paper's RecSim nets, timed over fewer steps where one
/// step is slow (1-NN at every proposal, on one thread, dominates at 500K items).
fn discrete_rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    let runs = [
        ("recsim", 1000, "exact"),
        ("recsim-100k", 200, "exact"),
        ("recsim-500k", 40, "exact"),
        ("recsim-500k", 200, "ivf"),
    ];
    for (env, steps, index) in runs {
        for (method, k) in [("td3", 1), ("savo", 3)] {
            let warmup = 200u64;
            let overrides: Map<String, serde_json::Value> = [
                ("total_steps", json!(warmup + steps)),
                ("eval_every", json!(warmup)),
                ("warmup_steps", json!(warmup)),
                ("eval_episodes", json!(1)),
                ("list_len", json!(k)),
                ("knn_index", json!(index)),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
            let job = JobSpec::resolve(method, env, 0, &overrides)?;
            // From the end of warm-up (after the env and its items are built) to the end.
            let seconds = timed_runs(&job, options, warmup, warmup + steps)?
                .into_iter()
                .map(|s| s * 1000.0 / steps as f64)
                .collect();
            let name = format!(
                "{method} (K = {k}) on {env}, {index} 1-NN, per 1K steps (timed over {steps})"
            );
            rows.push(BenchRow::new(name, median(seconds), "s"));
        }
    }
    Ok(rows)
}

/// Saves the job's checkpoint at each of `at` (to `path`, sizes and write times kept), stops
/// after the last; or hands `resume` over.
struct Checkpointing {
    key: String,
    path: PathBuf,
    at: Vec<u64>,
    written: Vec<(u64, f64)>,
    resume: Option<Checkpoint>,
}

impl Recorder for Checkpointing {
    fn eval(&mut self, _record: EvalRecord) {}
    fn stop_requested(&self) -> bool {
        self.at.is_empty() && !self.written.is_empty()
    }
    fn resume(&mut self) -> Option<Checkpoint> {
        self.resume.take()
    }
    fn checkpoint_due(&mut self, step: u64, _stopping: bool) -> bool {
        self.at.first().is_some_and(|at| step >= *at)
    }
    fn save_checkpoint(&mut self, step: u64, write: &mut WriteBody) -> Result<(), CheckpointError> {
        self.at.remove(0);
        let started = Instant::now();
        let temporary = Checkpoint::write_temporary(&self.path, &self.key, step, write)?;
        let io = |source| CheckpointError::Io {
            path: temporary.clone(),
            source,
        };
        let bytes = std::fs::metadata(&temporary).map_err(io)?.len();
        std::fs::rename(&temporary, &self.path).map_err(io)?;
        self.written.push((bytes, started.elapsed().as_secs_f64()));
        Ok(())
    }
}

/// Checkpoints of a Humanoid TD3 job (256-256 nets) through the trainer's own path: bytes per
/// replay transition (from two checkpoints 10K transitions apart), a 1M-transition replay's
/// checkpoint (networks, optimizers and envs included), and write and resume throughput.
fn checkpoint_rows(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    const FIRST: u64 = 10_000;
    const SECOND: u64 = 20_000;
    let overrides: Map<String, serde_json::Value> = [
        // Random warm-up actions only: what is timed is the checkpoint, not learning.
        // Stopped one step after the second checkpoint; resumed, two steps to its end.
        ("total_steps", json!(SECOND + 2)),
        ("warmup_steps", json!(SECOND + 2)),
        ("eval_every", json!(SECOND + 2)),
        ("eval_episodes", json!(1)),
        ("buffer_size", json!(1_000_000)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let job = JobSpec::resolve("td3", "humanoid", 0, &overrides)?;
    let dir = std::env::temp_dir().join(format!("savo-bench-{}", std::process::id()));
    let mut recorder = Checkpointing {
        key: job.key(),
        path: crate::checkpoint::path_of(&dir, &job.key()),
        at: vec![FIRST, SECOND],
        written: Vec::new(),
        resume: None,
    };
    let stopped = train(&job, options.device, &mut recorder)?;
    anyhow::ensure!(
        matches!(stopped, crate::train::Trained::Stopped { .. }),
        "the benchmark job was meant to stop at its checkpoint"
    );
    // Taken out, so that the resumed run is not asked to stop.
    let written = std::mem::take(&mut recorder.written);
    let [(small, _), (large, write_seconds)] = written[..] else {
        anyhow::bail!(
            "the benchmark job saved {} checkpoints, not 2",
            written.len()
        );
    };
    let per_row = (large - small) as f64 / (SECOND - FIRST) as f64;
    let fixed = small as f64 - FIRST as f64 * per_row;
    let started = Instant::now();
    recorder.resume = Checkpoint::read(&recorder.path)?;
    train(&job, options.device, &mut recorder)?;
    let resume_seconds = started.elapsed().as_secs_f64();
    std::fs::remove_dir_all(&dir)?;
    let mb = large as f64 / 1e6;
    Ok(vec![
        BenchRow::new(
            "checkpoint: bytes per humanoid replay transition",
            per_row,
            "B",
        ),
        BenchRow::new(
            "checkpoint without replay: nets, targets, Adam, envs",
            fixed / 1e6,
            "MB",
        ),
        BenchRow::new(
            "checkpoint of a 1M-transition humanoid td3 job (256-256)",
            (fixed + 1e6 * per_row) / 1e9,
            "GB",
        ),
        BenchRow::new(
            format!("checkpoint write, humanoid, {SECOND} transitions ({mb:.0} MB)"),
            mb / write_seconds,
            "MB/s",
        ),
        BenchRow::new(
            format!("checkpoint resume (read, verify, restore), {mb:.0} MB"),
            mb / resume_seconds,
            "MB/s",
        ),
    ])
}

/// The approximate index on RecSim's own items against exact search, one thread: recall@1
/// for queries near items (an item plus N(0, 0.1^2) noise per dimension, where trained
/// proposals land; 4096 of them) and uniform in the box (the worst case: far from every cell),
/// and the speed-up of 256-query batches, at the default `ivf_probe` and at the fewest probes
/// of [`PROBE_LADDER`] that reach recall 0.99 (the target). That operating point is
/// chosen on those queries, so its recall is measured again on 4096 fresh ones.
fn ivf_rows(env_name: &str, options: &BenchOptions) -> Result<Vec<BenchRow>> {
    let config = crate::catalog::schema().resolve(
        &(env::lookup(env_name)?.defaults)()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
    )?;
    let env = env::make(env_name, &config, 1)?;
    let exact = env.action_set().expect("a discrete task").exact();
    let (n, d, batch) = (exact.len(), exact.dim(), 256);
    let started = Instant::now();
    let knn = env::KnnParams::of(&config);
    let probe = knn.ivf_probe;
    let mut approximate = exact.exact().with_ivf(knn.ivf_cells, probe);
    let build = started.elapsed().as_secs_f64();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut near_items = || -> Vec<f32> {
        (0..16 * batch)
            .flat_map(|_| {
                let item = rng.random_range(0..n);
                exact
                    .rep(item)
                    .iter()
                    .map(|x| {
                        (x + 0.1 * rng.sample::<f32, _>(rand_distr::StandardNormal))
                            .clamp(-1.0, 1.0)
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let near = near_items();
    let fresh = near_items();
    let uniform: Vec<f32> = (0..batch * d)
        .map(|_| rng.random_range(-1.0..=1.0))
        .collect();
    let truth_near = exact.nearest(&near, 1);
    let truth_uniform = exact.nearest(&uniform, 1);
    let recall = |index: &ActionSet, queries: &[f32], truth: &[usize]| {
        let found = index.nearest(queries, 1);
        let hits = truth.iter().zip(&found).filter(|(a, b)| a == b).count();
        hits as f64 / truth.len() as f64
    };
    // The speed-ups over exact of `queries` (rows) at a time: exact's rate, the index's and
    // their ratio.
    let speed_up = |index: &ActionSet, queries: &[f32]| {
        paired_rates(
            options,
            queries.len() / d,
            || {
                std::hint::black_box(exact.nearest(queries, 1));
            },
            || {
                std::hint::black_box(index.nearest(queries, 1));
            },
        )
    };
    let timed = &near[..batch * d];
    let label = format!("ivf 1-NN, {n} x {d} RecSim items");
    let at_default = format!("{label}, probe {probe} (default)");
    let (exact_rate, rate, default_speed_up) = speed_up(&approximate, timed);
    let mut rows = vec![
        BenchRow::new(
            format!("{at_default}: recall@1, queries near items"),
            recall(&approximate, &near, &truth_near),
            "recall",
        )
        .at_least(0.99),
        BenchRow::new(
            format!("{at_default}: recall@1, uniform queries"),
            recall(&approximate, &uniform, &truth_uniform),
            "recall",
        ),
        BenchRow::new(
            format!("{at_default}: queries/s, median (exact's median {exact_rate:.0})"),
            rate,
            "queries/s",
        ),
        BenchRow::new(
            format!("{at_default}: speed-up over exact (index built in {build:.1} s)"),
            default_speed_up,
            "x",
        ),
    ];
    // Acting asks for one query at a time.
    rows.push(
        BenchRow::new(
            format!("{at_default}: speed-up, one query at a time (acting)"),
            speed_up(&approximate, &near[..d]).2,
            "x",
        )
        .at_least(10.0),
    );
    let ladder: Vec<(usize, f64)> = PROBE_LADDER
        .iter()
        .map(|p| {
            approximate.set_ivf_probe(*p);
            (*p, recall(&approximate, &near, &truth_near))
        })
        .collect();
    let listed: Vec<String> = ladder.iter().map(|(p, r)| format!("{p}: {r:.3}")).collect();
    match ladder.iter().find(|(_, r)| *r >= 0.99) {
        Some((fewest, reached)) => {
            approximate.set_ivf_probe(*fewest);
            // The default's measurement where the default is the fewest.
            let speed_up = if *fewest == probe {
                default_speed_up
            } else {
                speed_up(&approximate, timed).2
            };
            let at_fewest = format!(
                "{label}, fewest probes for recall@1 0.99 near items (by probe, {}): {fewest} \
                 (recall {reached:.3})",
                listed.join(", ")
            );
            let truth_fresh = exact.nearest(&fresh, 1);
            rows.push(
                BenchRow::new(
                    format!(
                        "{at_fewest}: recall@1, {} fresh queries near items",
                        fresh.len() / d
                    ),
                    recall(&approximate, &fresh, &truth_fresh),
                    "recall",
                )
                .at_least(0.99),
            );
            rows.push(
                BenchRow::new(format!("{at_fewest}: speed-up over exact"), speed_up, "x")
                    .at_least(10.0),
            );
        }
        None => rows.push(
            BenchRow::new(
                format!(
                    "{label}: no probe count of the ladder reaches recall@1 0.99 near items ({})",
                    listed.join(", ")
                ),
                0.0,
                "x",
            )
            .at_least(10.0),
        ),
    }
    Ok(rows)
}

/// The probe counts `bench` tries for the fewest that reach recall 0.99: every 4 from 8 to 48.
const PROBE_LADDER: [usize; 11] = [8, 12, 16, 20, 24, 28, 32, 36, 40, 44, 48];

/// TD3 end to end on Hopper at CleanRL's shape and settings (256-256 nets, batch 256, one
/// update per env step after a 1K-step warm-up, no gradient clipping), the learning phase timed, beside CleanRL's own TD3 in PyTorch
/// on one thread (`scripts/cleanrl_td3.py`, run by `SAVO_CLEANRL_PYTHON` or the venv of
/// `scripts/cleanrl-venv.sh`) in the same run; the ratio is skipped, saying so, without it.
fn side_by_side(options: &BenchOptions) -> Result<Vec<BenchRow>> {
    const WARMUP: u64 = 1_000;
    const LEARNING: u64 = 5_000;
    let rate = |flush: bool| -> Result<f64> {
        let overrides: Map<String, serde_json::Value> = [
            ("total_steps", json!(WARMUP + LEARNING)),
            ("warmup_steps", json!(WARMUP)),
            ("eval_every", json!(WARMUP)),
            ("eval_episodes", json!(1)),
            ("batch_size", json!(256)),
            ("actor_hidden", json!([256, 256])),
            ("critic_hidden", json!([256, 256])),
            // CleanRL does not clip gradients: the same algorithm, not only the same shape.
            ("grad_clip", json!(0.0)),
            ("flush_denormals", json!(flush)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let job = JobSpec::resolve("td3", "hopper", 0, &overrides)?;
        let seconds = timed_runs(&job, options, WARMUP, WARMUP + LEARNING)?;
        Ok(median(
            seconds.iter().map(|s| LEARNING as f64 / s).collect(),
        ))
    };
    let (rust, flushed) = (rate(false)?, rate(true)?);
    let name = "hopper td3 training, end to end (256-256, batch 256, learning phase)";
    let mut rows = vec![
        BenchRow::new(name, rust, "env steps/s"),
        BenchRow::new(
            "  the same with flush_denormals = true",
            flushed,
            "env steps/s",
        ),
    ];
    match cleanrl_rate(WARMUP, LEARNING) {
        Ok(python) => {
            rows.push(BenchRow::new(
                "hopper td3, CleanRL 1.2.0 (PyTorch, one thread), same shape",
                python,
                "env steps/s",
            ));
            for (label, ours) in [("", rust), (", flush_denormals", flushed)] {
                rows.push(
                    BenchRow::new(
                        format!("hopper td3 end to end, savo{label} over CleanRL"),
                        ours / python,
                        "x",
                    )
                    .at_least(1.4),
                );
            }
        }
        Err(why) => println!("(CleanRL side by side skipped: {why:#})"),
    }
    Ok(rows)
}

/// CleanRL's TD3 learning-phase rate on Hopper-v5, one thread, or why it could not run.
fn cleanrl_rate(warmup: u64, learning: u64) -> Result<f64> {
    let python = std::env::var("SAVO_CLEANRL_PYTHON").unwrap_or_else(|_| {
        let home = std::env::var("HOME").unwrap_or_default();
        format!("{home}/.cache/savo-cleanrl-venv/bin/python")
    });
    if !Path::new(&python).exists() {
        bail!(
            "no {python}; scripts/cleanrl-venv.sh installs it (pinned torch and gymnasium), \
             or set SAVO_CLEANRL_PYTHON"
        );
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/cleanrl_td3.py");
    let out = std::process::Command::new(&python)
        .env("OMP_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .args([
            script,
            "--total-steps",
            &(warmup + learning + 1).to_string(),
            "--learning-starts",
            &warmup.to_string(),
        ])
        .output()
        .with_context(|| python.clone())?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        bail!("{script} failed: {}", stderr.lines().last().unwrap_or(""));
    }
    let line = String::from_utf8_lossy(&out.stdout);
    let report: serde_json::Value =
        serde_json::from_str(line.trim()).with_context(|| format!("{script} printed {line}"))?;
    report["steps_per_second"]
        .as_f64()
        .with_context(|| format!("{script} printed no steps_per_second: {line}"))
}
