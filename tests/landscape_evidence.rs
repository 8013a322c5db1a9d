//! Issue 4's evidence on the landscape lab: SAVO (K = 3) ends closer to the optimum than TD3,
//! and its successive critics are pruned to the max-baseline.
//!
//! The ordering does not hold on every seed at this budget (the note on issue 4 counts it over
//! 10 seeds); these are seeds where it does, so a change that loses it fails here. It was
//! measured with the successive critics on the current proposals, so that is what runs here
//! (`successive_data = "current"`); with the stored proposals (the default) the same 10 seeds
//! give no ordering at this budget (docs/results/release2.md).

mod common;

use savo::agent::QProbe;
use savo::catalog::Catalog;
use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, Recorder, train};
use serde_json::json;

const SEEDS: [u64; 2] = [0, 9];
const STEPS: u64 = 8000;

fn job(method: &str, seed: u64) -> JobSpec {
    let mut overrides = common::overrides(&[
        ("total_steps", json!(STEPS)),
        ("eval_every", json!(STEPS)),
        ("batch_size", json!(64)),
        ("actor_hidden", json!([64, 64])),
        ("critic_hidden", json!([64, 64])),
        ("actor_lr", json!(1e-3)),
        ("critic_lr", json!(1e-3)),
    ]);
    if method == "savo" {
        overrides.insert("list_len".into(), json!(3));
        overrides.insert("successive_data".into(), json!("current"));
        overrides.insert("probe_steps".into(), json!([STEPS]));
    }
    JobSpec::resolve(&Catalog::builtin(), method, "landscape", seed, &overrides).unwrap()
}

#[derive(Default)]
struct Run {
    evals: Vec<EvalRecord>,
    probes: Vec<QProbe>,
}

impl Recorder for Run {
    fn eval(&mut self, record: EvalRecord) {
        self.evals.push(record);
    }
    fn probe(&mut self, _step: u64, _obs: &[f32], probe: QProbe) {
        self.probes.push(probe);
    }
}

impl Run {
    fn final_regret(&self) -> f64 {
        let last = self.evals.last().unwrap();
        last.metrics.iter().find(|(n, _)| n == "regret").unwrap().1
    }
}

#[test]
fn savo_k3_ends_closer_to_the_optimum_than_td3_and_prunes_below_the_baseline() {
    let jobs: Vec<JobSpec> = SEEDS
        .iter()
        .flat_map(|s| [job("td3", *s), job("savo", *s)])
        .collect();
    // One job per core, as a sweep runs them.
    let runs: Vec<Run> = std::thread::scope(|scope| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|j| {
                scope.spawn(move || {
                    let mut run = Run::default();
                    train(j, DeviceKind::Flex, &mut run).unwrap();
                    run
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (seed, pair) in SEEDS.iter().zip(runs.chunks(2)) {
        let (td3, savo) = (pair[0].final_regret(), pair[1].final_regret());
        eprintln!("seed {seed}: final regret td3 {td3:.3}, savo {savo:.3}");
        assert!(
            savo + 0.05 < td3,
            "seed {seed}: savo regret {savo:.3} vs td3 {td3:.3}"
        );
        // Pruning (the paper's Fig. 3): each successive critic sits at or above its baseline
        // max_{j<i} Qbar(s, a_j) nearly everywhere, up to a small regression error.
        for probe in pair[1].probes.iter().filter(|p| p.critic != "q0") {
            let baseline = probe.baseline.unwrap();
            let near = probe
                .values
                .iter()
                .filter(|q| **q >= baseline - 0.02)
                .count();
            let fraction = near as f64 / probe.values.len() as f64;
            let above = probe.values.iter().filter(|q| **q >= baseline).count();
            eprintln!(
                "seed {seed} {}: {fraction:.3} within 0.02 of the baseline {baseline:.3}, {:.3} at or above it",
                probe.critic,
                above as f64 / probe.values.len() as f64
            );
            assert!(
                fraction >= 0.9,
                "seed {seed} {}: {fraction:.3} of the grid within 0.02 of the baseline {baseline:.3}",
                probe.critic
            );
        }
    }
}
