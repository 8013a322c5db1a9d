//! SAVO: K = 1 is TD3 exactly; K > 1 runs deterministically and records its diagnostics.

use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, train};
use serde_json::{Map, Value, json};

fn job(method: &str, env: &str, k: usize, seed: u64) -> JobSpec {
    let overrides: Map<String, Value> = [
        ("total_steps", json!(600)),
        ("eval_every", json!(300)),
        ("warmup_steps", json!(200)),
        ("batch_size", json!(32)),
        ("eval_episodes", json!(4)),
        ("actor_hidden", json!([16, 16])),
        ("critic_hidden", json!([16, 16])),
        ("list_len", json!(k)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    JobSpec::resolve(method, env, seed, &overrides).unwrap()
}

fn curve(job: &JobSpec) -> Vec<EvalRecord> {
    let mut records = Vec::new();
    train(job, DeviceKind::Flex, &mut records).unwrap();
    records
}

#[test]
fn savo_with_k_1_gives_the_same_numbers_as_td3() {
    for env in ["pendulum", "landscape"] {
        let td3 = curve(&job("td3", env, 1, 3));
        let savo = curve(&job("savo", env, 1, 3));
        // Everything but the wall clock.
        let strip = |c: &[EvalRecord]| {
            c.iter()
                .map(|r| (r.step, r.return_mean, r.return_std, r.metrics.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(&td3), strip(&savo), "{env}");
    }
}

#[test]
fn savo_k_3_is_deterministic_and_records_diagnostics() {
    for method in ["savo", "savo-no-link"] {
        let j = job(method, "landscape", 3, 1);
        let (a, b) = (curve(&j), curve(&j));
        let strip = |c: &[EvalRecord]| {
            c.iter()
                .map(|r| (r.step, r.return_mean, r.metrics.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(&a), strip(&b), "{method}: same seed, same curve");
        let last = a.last().unwrap();
        let metric = |name: &str| {
            last.metrics
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, v)| *v)
        };
        assert!(metric("successive_critic_loss").unwrap().is_finite());
        let shares: f64 = (0..3)
            .map(|i| metric(&format!("chosen_share_{i}")).unwrap())
            .sum();
        assert!(
            (shares - 1.0).abs() < 1e-9,
            "{method}: shares sum to {shares}"
        );
        assert!(
            metric("q_improvement").unwrap() >= 0.0,
            "the chosen action is the best by Q1"
        );
    }
}
