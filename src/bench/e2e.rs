//! TD3 end to end on Hopper beside CleanRL's TD3 at the same shape and settings.

use super::timing::{median, timed_runs};
use super::{BenchOptions, BenchRow};
use crate::nn::flops;
use crate::train::JobSpec;
use anyhow::{Context, Result, bail};
use serde_json::{Map, json};
use std::path::Path;

/// TD3 end to end on Hopper at CleanRL's shape and settings (256-256 nets, batch 256, one
/// update per env step after a 1K-step warm-up, no gradient clipping), the learning phase timed, beside CleanRL's own TD3 in PyTorch
/// on one thread (`scripts/cleanrl_td3.py`, run by `SAVO_CLEANRL_PYTHON` or the venv of
/// `scripts/cleanrl-venv.sh`) in the same run; the ratio is skipped, saying so, without it.
/// savo's rows carry the matrix-product FLOPs per learning step (counted over whole runs, so
/// the evaluations' few forward passes ride along), against `peak` GFLOP/s.
pub(super) fn side_by_side(options: &BenchOptions, peak: f64) -> Result<Vec<BenchRow>> {
    const WARMUP: u64 = 1_000;
    const LEARNING: u64 = 5_000;
    let rate = |flush: bool| -> Result<(f64, f64)> {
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
