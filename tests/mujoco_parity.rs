//! MuJoCo v5 parity: replays trajectories recorded with Python Gymnasium 1.4.0 and mujoco 3.17.0
//! (`scripts/record_parity.py mujoco`) from the same post-reset states and float32 actions, and
//! compares observations, rewards, terminated and truncated.

mod common;

use savo::env::{Mujoco, Task, VecEnv};
use serde_json::Value;

#[test]
fn every_task_matches_gymnasium_to_1e_9() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/mujoco_v5.json");
    let fixture: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    for task in Task::ALL {
        let recorded = &fixture["tasks"][task.name()];
        let (mut obs_diff, mut reward_diff, mut steps) = (0.0f64, 0.0f64, 0);
        for episode in recorded["episodes"].as_array().unwrap() {
            let mut env = Mujoco::vectorized(task, 1).unwrap();
            env.reset(0);
            let sim = env.copy_mut(0);
            sim.set_state(
                &common::floats(&episode["qpos"]),
                &common::floats(&episode["qvel"]),
            );
            for (t, action) in episode["actions"].as_array().unwrap().iter().enumerate() {
                let action: Vec<f32> = common::floats(action)
                    .into_iter()
                    .map(|a| a as f32)
                    .collect();
                let (obs, reward, terminated, truncated) = sim.step_copy(&action, &action);
                let expected = common::floats(&episode["obs"][t]);
                assert_eq!(
                    obs.len(),
                    expected.len(),
                    "{} observation size",
                    task.name()
                );
                for (a, b) in obs.iter().zip(&expected) {
                    obs_diff = obs_diff.max((a - b).abs());
                }
                reward_diff =
                    reward_diff.max((reward - episode["rewards"][t].as_f64().unwrap()).abs());
                assert_eq!(
                    terminated,
                    episode["terminated"][t].as_bool().unwrap(),
                    "{} terminated at {t}",
                    task.name()
                );
                assert_eq!(
                    truncated,
                    episode["truncated"][t].as_bool().unwrap(),
                    "{} truncated at {t}",
                    task.name()
                );
                steps += 1;
            }
        }
        eprintln!(
            "{:<24} {steps:>5} steps  max |obs diff| {obs_diff:.3e}  max |reward diff| {reward_diff:.3e}",
            task.name()
        );
        assert!(
            obs_diff <= 1e-9 && reward_diff <= 1e-9,
            "{}: obs {obs_diff:e}, reward {reward_diff:e}",
            task.name()
        );
    }
}

#[test]
fn spaces_match_gymnasium() {
    let dims = [
        (Task::Hopper, 11, 3),
        (Task::Walker2d, 17, 6),
        (Task::HalfCheetah, 17, 6),
        (Task::Ant, 105, 8),
        (Task::Humanoid, 348, 17),
        (Task::InvertedPendulum, 4, 1),
        (Task::InvertedDoublePendulum, 9, 1),
    ];
    for (task, obs, act) in dims {
        let env = Mujoco::vectorized(task, 1).unwrap();
        assert_eq!(
            (env.observation_space().dim(), env.action_space().dim()),
            (obs, act),
            "{}",
            task.name()
        );
    }
    let hopper = Mujoco::vectorized(Task::Hopper, 1).unwrap();
    assert_eq!(hopper.action_space().low, vec![-1.0; 3]);
    let humanoid = Mujoco::vectorized(Task::Humanoid, 1).unwrap();
    assert_eq!(humanoid.action_space().high, vec![0.4; 17]);
}
