//! The baselines (SPEC section 1): each learns on `landscape` (its regret shrinks from the
//! untrained value), is deterministic, and runs on discrete tasks where it applies.

mod common;

use common::{curve, points};
use savo::catalog::Catalog;
use savo::train::JobSpec;
use serde_json::{Map, json};

const METHODS: [&str; 5] = [
    "wolpertinger",
    "td3-sampling",
    "cem",
    "greedy-ac",
    "greedy-td3",
];

fn job(method: &str, env: &str, steps: u64, seed: u64) -> JobSpec {
    let overrides = common::overrides(&[
        ("total_steps", json!(steps)),
        ("eval_every", json!(steps)),
        ("warmup_steps", json!(500)),
        ("batch_size", json!(64)),
        ("actor_hidden", json!([64, 64])),
        ("critic_hidden", json!([64, 64])),
        ("actor_lr", json!(1e-3)),
        ("critic_lr", json!(1e-3)),
        ("list_len", json!(3)),
        ("items", json!(500)),
        ("eval_episodes", json!(100)),
    ]);
    JobSpec::resolve(&Catalog::builtin(), method, env, seed, &overrides).unwrap()
}

/// Runs `f` for every method, all at once (each job on its own thread).
fn each_method<T: Send>(f: impl Fn(&str) -> T + Sync) -> Vec<T> {
    std::thread::scope(|scope| {
        let f = &f;
        let handles: Vec<_> = METHODS.iter().map(|m| scope.spawn(move || f(m))).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

#[test]
fn every_baseline_shrinks_its_gap_to_the_landscape_optimum() {
    let results = each_method(|method| {
        let c = curve(&job(method, "landscape", 3000, 0));
        let (start, end) = (c.first().unwrap(), c.last().unwrap());
        (
            start.metric("regret").unwrap(),
            end.metric("regret").unwrap(),
            // Actions scored by Q1 per acting step; the greedy methods score theirs in updates.
            end.metric("q_evaluations")
                .or_else(|| end.metric("proposal_samples"))
                .unwrap(),
        )
    });
    for (method, (untrained, trained, q_evaluations)) in METHODS.iter().zip(results) {
        assert!(
            trained < untrained - 0.1,
            "{method}: regret {untrained:.3} untrained, {trained:.3} after 3000 steps"
        );
        assert!(
            q_evaluations >= 3.0,
            "{method}: {q_evaluations} Q evaluations per step"
        );
    }
}

#[test]
fn every_baseline_is_deterministic_on_continuous_and_discrete_tasks() {
    each_method(|method| {
        let envs: &[&str] = if method == "greedy-ac" {
            &["pendulum"]
        } else {
            &["pendulum", "mine", "recsim"]
        };
        for env in envs {
            let j = job(method, env, 700, 3);
            let (a, b) = (points(&curve(&j)), points(&curve(&j)));
            assert_eq!(a, b, "{method} on {env}: same seed, same curve");
            assert!(a.iter().all(|p| p.1.is_finite()), "{method} on {env}");
        }
    });
    // Greedy-AC's likelihood update has no meaning over an item set: refused up front.
    let err = JobSpec::resolve(&Catalog::builtin(), "greedy-ac", "mine", 0, &Map::new())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("continuous tasks only"), "{err}");
}

#[test]
fn wolpertinger_candidates_grow_with_k_frac_on_discrete_tasks_only() {
    let mut overrides = job("wolpertinger", "recsim", 600, 0).config.to_map();
    overrides.insert("k_frac".into(), json!(0.02));
    let j = JobSpec::resolve(&Catalog::builtin(), "wolpertinger", "recsim", 0, &overrides).unwrap();
    let last = curve(&j).pop().unwrap();
    // 2% of 500 items.
    assert_eq!(last.metric("q_evaluations"), Some(10.0));
    let err = JobSpec::resolve(
        &Catalog::builtin(),
        "wolpertinger",
        "landscape",
        0,
        &overrides,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(err.contains("k_frac"), "{err}");
}
