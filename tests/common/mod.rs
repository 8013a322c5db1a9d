//! Helpers shared by the integration tests.

#![allow(dead_code)] // each test binary uses its own share of them

use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, train};
use serde_json::{Map, Value, json};

/// A job small enough for a test: 600 steps, evaluations at 0, 300 and 600 (4 episodes), a
/// 200-step warm-up, batch 32, 16-16 nets; `pairs` override any of it.
pub fn small_overrides(pairs: &[(&str, Value)]) -> Map<String, Value> {
    let mut map: Map<String, Value> = [
        ("total_steps", json!(600)),
        ("eval_every", json!(300)),
        ("warmup_steps", json!(200)),
        ("batch_size", json!(32)),
        ("eval_episodes", json!(4)),
        ("actor_hidden", json!([16, 16])),
        ("critic_hidden", json!([16, 16])),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    for (k, v) in pairs {
        map.insert(k.to_string(), v.clone());
    }
    map
}

/// Every evaluation of `job`.
pub fn curve(job: &JobSpec) -> Vec<EvalRecord> {
    let mut records = Vec::new();
    train(job, DeviceKind::Flex, &mut records).unwrap();
    records
}
