//! Learning claims, shown by runs: TD3 learns Pendulum-v1.

mod common;

use savo::catalog::Catalog;
use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, train};
use serde_json::json;

/// The test hyperparameters: small nets and a higher learning rate, so 15K steps take seconds.
fn pendulum_job(seed: u64) -> JobSpec {
    let overrides = common::overrides(&[
        ("total_steps", json!(15_000)),
        ("eval_every", json!(2_500)),
        ("actor_hidden", json!([64, 64])),
        ("critic_hidden", json!([64, 64])),
        ("actor_lr", json!(1e-3)),
        ("critic_lr", json!(1e-3)),
    ]);
    JobSpec::resolve(&Catalog::builtin(), "td3", "pendulum", seed, &overrides).unwrap()
}

#[test]
fn td3_learns_pendulum_within_15k_steps() {
    let job = pendulum_job(0);
    let mut curve: Vec<EvalRecord> = Vec::new();
    let summary = train(&job, DeviceKind::Flex, &mut curve)
        .and_then(savo::train::Trained::finished)
        .unwrap();
    for r in &curve {
        eprintln!(
            "step {:>6}  return {:>9.1} ± {:>6.1}  {:?}",
            r.step, r.return_mean, r.return_std, r.metrics
        );
    }
    eprintln!("{summary:?}");
    assert_eq!(summary.env_steps, 15_000);
    let untrained = curve[0].return_mean;
    let last = curve.last().unwrap();
    assert_eq!(last.step, 15_000);
    assert!(untrained < -900.0, "untrained return {untrained}");
    assert!(
        last.return_mean > -400.0,
        "final eval return {}",
        last.return_mean
    );
}
