//! Hard variants: NumPy-compatible regions, their valid volume, and what an invalid action does.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use savo::catalog::Catalog;
use savo::config::Checked;
use savo::env::{Mujoco, Regions, Task, VecEnv, volume_multiplier};
use serde_json::{Value, json};

#[test]
fn regions_match_numpy_and_valid_fraction_matches_monte_carlo() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/hard_regions.json"
    );
    let fixture: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    for task in Task::ALL {
        let rec = &fixture["tasks"][task.name()];
        let dim = rec["dim"].as_u64().unwrap() as usize;
        let regions = Regions::new(dim, volume_multiplier(task));
        assert_eq!(
            regions.centres[0], 0.6964691855978616,
            "first centre of RandomState(123)"
        );
        for (r, row) in rec["first_rows"].as_array().unwrap().iter().enumerate() {
            for (j, v) in row.as_array().unwrap().iter().enumerate() {
                assert_eq!(
                    regions.centres[r * dim + j],
                    v.as_f64().unwrap(),
                    "{} centre {r},{j}",
                    task.name()
                );
            }
        }
        let sum: f64 = regions.centres.iter().sum();
        assert!(
            (sum - rec["centre_sum"].as_f64().unwrap()).abs() < 1e-9,
            "{}",
            task.name()
        );
        assert!(
            (regions.radius - rec["radius"].as_f64().unwrap()).abs() < 1e-12,
            "{}",
            task.name()
        );

        let samples = 200_000;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut point = vec![0.0; dim];
        let valid = (0..samples)
            .filter(|_| {
                point.iter_mut().for_each(|p| *p = rng.random::<f64>());
                regions.contains(&point)
            })
            .count();
        let ours = valid as f64 / samples as f64;
        let numpy = rec["valid_fraction"].as_f64().unwrap();
        // Two independent estimates: their difference has std sqrt(2 p (1 - p) / n) < 0.0016.
        eprintln!(
            "{:<24} dim {dim:>2}  radius {:.4}  valid fraction {ours:.4} (NumPy {numpy:.4})",
            task.name(),
            regions.radius
        );
        assert!(
            (ours - numpy).abs() < 0.007,
            "{}: {ours} vs {numpy}",
            task.name()
        );
        assert!(
            ours > 0.3 && ours < 0.95,
            "{}: a hard task is neither trivial nor impossible",
            task.name()
        );
    }
}

#[test]
fn an_invalid_action_steps_zero_control_and_pays_invalid_reward() {
    let config = savo::catalog::Catalog::builtin()
        .schema()
        .resolve(
            &[("invalid_reward".into(), json!(-7.5))]
                .into_iter()
                .collect(),
        )
        .unwrap();
    let mut hard = Catalog::builtin().env("hopper-hard", &config, 1).unwrap();
    let mut plain = Mujoco::vectorized(Task::Hopper, 1).unwrap();
    let regions = Regions::new(3, volume_multiplier(Task::Hopper));
    // Scan actions for one inside and one outside every ball ([-1, 1] maps to [0, 1]).
    let to_unit = |a: &[f32]| {
        a.iter()
            .map(|x| (f64::from(*x) + 1.0) / 2.0)
            .collect::<Vec<f64>>()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut pick = |want: bool| loop {
        let a: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        if regions.contains(&to_unit(&a)) == want {
            return a;
        }
    };
    let (valid, invalid) = (pick(true), pick(false));

    let start = hard.reset(3);
    assert_eq!(start, plain.reset(3), "same seed, same start");
    let out = hard.step(&valid);
    let reference = plain.step(&valid);
    assert_eq!(out.metrics, vec![1.0]);
    assert_eq!(out.reward, reference.reward);
    assert_eq!(out.obs, reference.obs);

    let out = hard.step(&invalid);
    let zero = plain.step(&[0.0; 3]);
    assert_eq!(out.metrics, vec![0.0]);
    assert_eq!(out.reward, vec![-7.5]);
    assert_eq!(out.obs, zero.obs, "zero control was executed");
    assert_eq!(out.terminated, zero.terminated);
}

#[test]
fn pendulums_first_step_is_always_valid() {
    let config = Checked::default();
    let regions = Regions::new(1, volume_multiplier(Task::InvertedPendulum));
    // Find an invalid torque (the action range is [-3, 3]).
    let invalid = (0..600)
        .map(|i| -3.0 + i as f32 * 0.01)
        .find(|a| !regions.contains(&[(f64::from(*a) + 3.0) / 6.0]))
        .unwrap();
    let mut env = Catalog::builtin()
        .env("invertedpendulum-hard", &config, 1)
        .unwrap();
    env.reset(0);
    assert_eq!(
        env.step(&[invalid]).metrics,
        vec![1.0],
        "first step of the episode"
    );
    assert_eq!(env.step(&[invalid]).metrics, vec![0.0], "second step");
}
