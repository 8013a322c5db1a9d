//! Pendulum-v1 parity: replays trajectories recorded with Python Gymnasium 1.4.0
//! (`scripts/record_parity.py pendulum`) from the same post-reset states and actions.

use savo::env::{Pendulum, VecEnv};
use serde_json::Value;

#[test]
fn pendulum_matches_gymnasium() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/pendulum_v1.json"
    ))
    .unwrap();
    let fixture: Value = serde_json::from_str(&text).unwrap();
    let floats = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let mut steps = 0;
    let mut max_reward_diff = 0.0f64;
    for episode in fixture["episodes"].as_array().unwrap() {
        let state = floats(&episode["state"]);
        let mut env = Pendulum::vectorized(1);
        env.reset(0);
        env.copy_mut(0).set_state(state[0], state[1]);
        let n = episode["actions"].as_array().unwrap().len();
        for t in 0..n {
            let action = floats(&episode["actions"][t]);
            let out = env.step(&[action[0] as f32]);
            let obs: Vec<f32> = floats(&episode["obs"][t])
                .into_iter()
                .map(|x| x as f32)
                .collect();
            assert_eq!(out.final_obs, obs, "observation at step {t}");
            let reward = episode["rewards"][t].as_f64().unwrap();
            // To 1e-9, not bit for bit: NumPy's float64 sin (SVML on AVX-512) and glibc's differ
            // in the last bit now and then, and the f64 state carries it on.
            assert!(
                (out.reward[0] - reward).abs() <= 1e-9,
                "reward at step {t}: {} vs {reward}",
                out.reward[0]
            );
            max_reward_diff = f64::max(max_reward_diff, (out.reward[0] - reward).abs());
            assert_eq!(
                out.terminated[0],
                episode["terminated"][t].as_bool().unwrap()
            );
            assert_eq!(
                out.truncated[0],
                episode["truncated"][t].as_bool().unwrap(),
                "step {t}"
            );
            steps += 1;
        }
        assert!(
            episode["truncated"][n - 1].as_bool().unwrap(),
            "episodes run to the time limit"
        );
    }
    assert_eq!(steps, 3 * 200);
    eprintln!("max |reward difference| = {max_reward_diff:e}");
}
