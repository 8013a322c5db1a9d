//! TD3 end to end on Hopper beside CleanRL's TD3 at the same shape and settings.

use super::timing::{median, timed_runs};
use super::{BenchOptions, BenchRow};
use anyhow::{Context, Result, bail};
use savo::catalog::Catalog;
use savo::nn::flops;
use savo::train::JobSpec;
use serde_json::{Map, json};
use std::path::Path;
use std::sync::Arc;

/// CleanRL's `learning_starts`: uniform random actions, no update, for this many steps.
pub(super) const WARMUP: u64 = 1_000;

/// One of CleanRL's TD3 scripts, as ported under `scripts/`, and the speed savo's TD3 should
/// reach over it.
struct Reference {
    label: &'static str,
    script: &'static str,
    target: f64,
}

/// CleanRL's TD3 in PyTorch and in JAX (XLA compiles each update into one fused program, so
/// it is the faster peer), both on one thread.
const REFERENCES: [Reference; 2] = [
    Reference {
        label: "PyTorch",
        script: "cleanrl_td3.py",
        target: 1.4,
    },
    Reference {
        label: "JAX",
        script: "cleanrl_td3_jax.py",
        target: 1.2,
    },
];

/// TD3 end to end on Hopper at CleanRL's shape and settings (256-256 nets, batch 256, one
/// update per env step after a 1K-step warm-up, no gradient clipping), the learning phase
/// timed, beside CleanRL's own TD3 in PyTorch and in JAX on one thread (`scripts/`, run by
/// `SAVO_CLEANRL_PYTHON` or the venv of `scripts/cleanrl-venv.sh`) in the same run and on the
/// same core (the bench holds itself and the scripts to the first core it may use: `taskset
/// -c 1 savo-bench` runs every side on core 1, one after the other); a ratio is
/// skipped, saying so, where its
/// script cannot run. savo's rows carry the matrix-product FLOPs per learning step (counted
/// over whole runs, so the evaluations' few forward passes ride along), against `peak`
/// GFLOP/s.
pub(super) fn side_by_side(options: &BenchOptions, peak: f64) -> Result<Vec<BenchRow>> {
    const LEARNING: u64 = 5_000;
    let _pinned = match OneCore::hold() {
        Ok((pinned, cpu)) => {
            println!("(e2e: savo and the CleanRL scripts all on core {cpu})");
            Some(pinned)
        }
        Err(why) => {
            println!("(e2e: not pinned to a core, {why:#})");
            None
        }
    };
    let rate = |flush: bool| -> Result<(f64, f64)> {
        let job = cleanrl_shaped(&options.catalog, WARMUP + LEARNING, WARMUP, flush)?;
        let before = flops::counted();
        let seconds = timed_runs(&job, options, WARMUP, WARMUP + LEARNING)?;
        let flop = (flops::counted() - before) as f64 / (seconds.len() as u64 * LEARNING) as f64;
        let rate = median(seconds.iter().map(|s| LEARNING as f64 / s).collect());
        Ok((rate, flop))
    };
    let ((rust, flop), (flushed, flushed_flop)) = (rate(false)?, rate(true)?);
    let name = "hopper td3 training, end to end (256-256, batch 256, learning phase)";
    let mut rows = vec![
        BenchRow::new(name, rust, "env steps/s").of_peak(flop, peak),
        BenchRow::new(
            "  the same with flush_denormals = true",
            flushed,
            "env steps/s",
        )
        .of_peak(flushed_flop, peak),
    ];
    for reference in &REFERENCES {
        match cleanrl_rate(reference.script, WARMUP, LEARNING) {
            Ok(python) => {
                rows.push(BenchRow::new(
                    format!(
                        "hopper td3, CleanRL ({}, one thread), same shape",
                        reference.label
                    ),
                    python,
                    "env steps/s",
                ));
                rows.push(
                    BenchRow::new(
                        format!(
                            "hopper td3 end to end, savo over CleanRL {}",
                            reference.label
                        ),
                        rust / python,
                        "x",
                    )
                    .at_least(reference.target),
                );
                rows.push(BenchRow::new(
                    format!(
                        "  savo with flush_denormals over CleanRL {}",
                        reference.label
                    ),
                    flushed / python,
                    "x",
                ));
            }
            Err(why) => println!(
                "(CleanRL {} side by side skipped: {why:#})",
                reference.label
            ),
        }
    }
    Ok(rows)
}

/// TD3 on Hopper at CleanRL's shape and settings, `total_steps` long, evaluated (one episode)
/// every `eval_every` steps.
pub(super) fn cleanrl_shaped(
    catalog: &Arc<Catalog>,
    total_steps: u64,
    eval_every: u64,
    flush: bool,
) -> Result<JobSpec> {
    let overrides: Map<String, serde_json::Value> = [
        ("total_steps", json!(total_steps)),
        ("warmup_steps", json!(WARMUP)),
        ("eval_every", json!(eval_every)),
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
    Ok(JobSpec::resolve(catalog, "td3", "hopper", 0, &overrides)?)
}

/// The learning-phase rate of CleanRL's TD3 `script` (under `scripts/`) on Hopper-v5, one
/// thread, or why it could not run.
fn cleanrl_rate(script: &str, warmup: u64, learning: u64) -> Result<f64> {
    let python = std::env::var("SAVO_CLEANRL_PYTHON").unwrap_or_else(|_| {
        let home = std::env::var("HOME").unwrap_or_default();
        format!("{home}/.cache/savo-cleanrl-venv/bin/python")
    });
    if !Path::new(&python).exists() {
        bail!(
            "no {python}; scripts/cleanrl-venv.sh installs it (pinned torch, jax and gymnasium), \
             or set SAVO_CLEANRL_PYTHON"
        );
    }
    let script = format!("{}/scripts/{script}", env!("CARGO_MANIFEST_DIR"));
    let mut command = std::process::Command::new(&python);
    command
        .env("OMP_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .args([
            script.as_str(),
            "--total-steps",
            &(warmup + learning + 1).to_string(),
            "--learning-starts",
            &warmup.to_string(),
        ]);
    let out = command.output().with_context(|| python.clone())?;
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

/// This thread held to one core while alive, its earlier affinity restored on drop: the
/// first core it may run on, so that savo's side and the reference scripts, which inherit the
/// thread's affinity, run on the same core (XLA and PyTorch would otherwise spread their
/// thread pools over every core).
struct OneCore {
    #[cfg(target_os = "linux")]
    earlier: libc::cpu_set_t,
}

impl OneCore {
    /// Holds this thread to its first allowed core, or says why not (the bench then runs
    /// unpinned and prints so).
    #[cfg(target_os = "linux")]
    fn hold() -> Result<(Self, usize)> {
        let set_size = size_of::<libc::cpu_set_t>();
        // SAFETY: plain libc calls on zeroed, properly sized `cpu_set_t`s of this thread.
        unsafe {
            let mut earlier: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, set_size, &mut earlier) != 0 {
                return Err(std::io::Error::last_os_error()).context("sched_getaffinity");
            }
            let cpu = (0..libc::CPU_SETSIZE as usize)
                .find(|&cpu| libc::CPU_ISSET(cpu, &earlier))
                .context("no core in this thread's affinity")?;
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut one);
            if libc::sched_setaffinity(0, set_size, &one) != 0 {
                return Err(std::io::Error::last_os_error()).context("sched_setaffinity");
            }
            Ok((Self { earlier }, cpu))
        }
    }

    #[cfg(not(target_os = "linux"))]
    fn hold() -> Result<(Self, usize)> {
        bail!("pinning to a core is implemented for Linux only")
    }
}

#[cfg(target_os = "linux")]
impl Drop for OneCore {
    fn drop(&mut self) {
        // SAFETY: restores this thread's own affinity as it was.
        unsafe { libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &self.earlier) };
    }
}
