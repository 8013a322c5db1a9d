//! The paper's ordering where it is clear at a small budget (issue 10): on RecSim (10K items)
//! with the settings of `sweeps/fidelity-release2.toml` (release 2's fidelity sweep: the paper's
//! text variant, Gaussian exploration), SAVO (K = 3) is ahead of TD3 after 50K steps
//! (16 copies, 20 updates every 1000 steps: 980 updates). The sweep's 5 seeds at this step
//! (docs/results/release2.md): SAVO 11.6, 12.7, 12.4, 13.8, 12.8; TD3 10.9, 9.7, 9.8, 9.7,
//! 9.6. This runs its first two seeds, cut at 50K steps (evaluation draws nothing from training,
//! so the runs are the sweep's up to that step).

use savo::catalog::Catalog;
use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, train};
use std::path::Path;

const STEPS: u64 = 50_000;

#[test]
fn savo_is_ahead_of_td3_on_recsim_with_the_papers_settings() {
    let sweep = savo::sweep::load(
        &Catalog::builtin(),
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps/fidelity-release2.toml"),
    )
    .unwrap();
    let jobs: Vec<JobSpec> = ["td3", "savo"]
        .iter()
        .flat_map(|method| {
            sweep
                .jobs
                .iter()
                .filter(|j| j.env == "recsim" && j.method == *method && j.seed < 2)
                .cloned()
                .map(|j| JobSpec {
                    config: j
                        .config
                        .clone()
                        .with(|c| (c.total_steps, c.eval_every) = (STEPS, STEPS))
                        .unwrap(),
                    ..j
                })
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(jobs.len(), 4);
    let last: Vec<EvalRecord> = std::thread::scope(|scope| {
        let handles: Vec<_> = jobs
            .iter()
            .map(|j| {
                scope.spawn(move || {
                    let mut records = Vec::new();
                    train(j, DeviceKind::Flex, &mut records).unwrap();
                    records.pop().unwrap()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let (td3, savo) = last.split_at(2);
    for seed in 0..2 {
        let (t, s) = (td3[seed].return_mean, savo[seed].return_mean);
        let actor0 = savo[seed].metric("return_actor0").unwrap();
        let improvement = savo[seed].metric("q_improvement").unwrap();
        eprintln!(
            "seed {seed}: td3 {t:.2}, savo {s:.2} (actor 0 alone {actor0:.2}, Q improvement {improvement:.3})"
        );
        assert!(s > t + 0.3, "seed {seed}: savo {s:.2} vs td3 {t:.2}");
        // Fig. 4b: the full list beats actor 0 alone; Fig. 4a: the chosen action beats a_0.
        assert!(
            s > actor0 + 0.3,
            "seed {seed}: savo {s:.2} vs actor 0 {actor0:.2}"
        );
        assert!(
            improvement > 0.0,
            "seed {seed}: Q improvement {improvement}"
        );
    }
    let mean = |r: &[EvalRecord]| r.iter().map(|r| r.return_mean).sum::<f64>() / 2.0;
    assert!(
        mean(savo) > mean(td3) + 1.0,
        "savo {} vs td3 {}",
        mean(savo),
        mean(td3)
    );
}
