//! Gymnasium `Pendulum-v1`, exactly: the same dynamics, reward, bounds and 200-step limit.
//!
//! Gymnasium keeps the state in f64 and the action in f32; NumPy 2's promotion rules keep
//! `0.001 * u**2` and `3.0 * u` in f32. Both are reproduced: observations match Gymnasium's bit
//! for bit over 200 steps and rewards to 3e-11 (NumPy's SVML `sin` and glibc's differ in the last
//! bit now and then, and the state carries it), checked against a recording in `tests/pendulum_parity.rs`. Only the reset draw differs:
//! Gymnasium uses NumPy's PCG64, this uses the crate's own seeded generator.

use super::{BoxSpace, EnvEntry, Step, VecEnv, copy_seed};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::f64::consts::PI;

pub(super) const ENTRY: EnvEntry = EnvEntry {
    name: "pendulum",
    discrete: false,
    summary: "Gymnasium Pendulum-v1 (swing-up, 200 steps, 1-D torque)",
    defaults: || vec![("warmup_steps", json!(1000))],
    episode_limit: |_| MAX_EPISODE_STEPS as usize,
    own_keys: &[],
    make: |_, n| Ok(Box::new(Pendulum::new(n))),
};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;
pub const MAX_EPISODE_STEPS: u32 = 200;

#[derive(Serialize, Deserialize)]
struct Copy {
    theta: f64,
    theta_dot: f64,
    steps: u32,
    rng: ChaCha8Rng,
}

impl Copy {
    fn reset(&mut self) {
        self.theta = self.rng.random_range(-PI..PI);
        self.theta_dot = self.rng.random_range(-1.0..1.0);
        self.steps = 0;
    }

    fn observe(&self, out: &mut [f32]) {
        out[0] = self.theta.cos() as f32;
        out[1] = self.theta.sin() as f32;
        out[2] = self.theta_dot as f32;
    }

    /// One Gymnasium step; returns the reward.
    fn step(&mut self, action: f32) -> f64 {
        let u = action.clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let costs =
            angle_normalize(th).powi(2) + 0.1 * thdot * thdot + f64::from(0.001f32 * (u * u));
        let torque_term = f64::from(3.0f32 * u); // 3.0 / (m * l^2) * u, in f32 as NumPy does
        let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + torque_term / (M * L * L)) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        self.steps += 1;
        -costs
    }
}

/// `((x + pi) mod 2 pi) - pi` with NumPy's floored modulo.
fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

pub struct Pendulum {
    copies: Vec<Copy>,
    observation_space: BoxSpace,
    action_space: BoxSpace,
}

impl Pendulum {
    pub fn new(num_envs: usize) -> Self {
        let copies = (0..num_envs)
            .map(|_| Copy {
                theta: 0.0,
                theta_dot: 0.0,
                steps: 0,
                rng: ChaCha8Rng::seed_from_u64(0),
            })
            .collect();
        let high = vec![1.0, 1.0, MAX_SPEED as f32];
        Self {
            copies,
            observation_space: BoxSpace::new(high.iter().map(|h| -h).collect(), high),
            action_space: BoxSpace::uniform(1, -MAX_TORQUE, MAX_TORQUE),
        }
    }

    /// Puts copy `index` in the given state (parity tests start from recorded states).
    pub fn set_state(&mut self, index: usize, theta: f64, theta_dot: f64) {
        let copy = &mut self.copies[index];
        copy.theta = theta;
        copy.theta_dot = theta_dot;
        copy.steps = 0;
    }

    pub fn observation(&self) -> Vec<f32> {
        let mut obs = vec![0.0; 3 * self.copies.len()];
        for (copy, out) in self.copies.iter().zip(obs.chunks_mut(3)) {
            copy.observe(out);
        }
        obs
    }
}

impl Persist for Pendulum {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.copies)
    }
}

impl VecEnv for Pendulum {
    fn num_envs(&self) -> usize {
        self.copies.len()
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        for (i, copy) in self.copies.iter_mut().enumerate() {
            copy.rng = ChaCha8Rng::seed_from_u64(copy_seed(seed, i));
            copy.reset();
        }
        self.observation()
    }

    fn step(&mut self, actions: &[f32]) -> Step {
        let n = self.copies.len();
        let mut step = Step {
            obs: vec![0.0; 3 * n],
            final_obs: vec![0.0; 3 * n],
            reward: Vec::with_capacity(n),
            terminated: vec![false; n],
            truncated: Vec::with_capacity(n),
            metrics: Vec::new(),
        };
        for (i, copy) in self.copies.iter_mut().enumerate() {
            step.reward.push(copy.step(actions[i]));
            copy.observe(&mut step.final_obs[3 * i..3 * i + 3]);
            let truncated = copy.steps >= MAX_EPISODE_STEPS;
            step.truncated.push(truncated);
            if truncated {
                copy.reset();
            }
            copy.observe(&mut step.obs[3 * i..3 * i + 3]);
        }
        step
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncates_at_200_and_resets() {
        let mut env = Pendulum::new(2);
        env.reset(7);
        for t in 1..=MAX_EPISODE_STEPS {
            let step = env.step(&[0.5, -0.5]);
            assert_eq!(step.truncated, vec![t == MAX_EPISODE_STEPS; 2]);
            assert_eq!(step.terminated, vec![false; 2]);
            assert!(step.reward.iter().all(|r| *r <= 0.0 && *r >= -16.3));
        }
        assert!(env.copies.iter().all(|c| c.steps == 0));
    }

    #[test]
    fn same_seed_same_states_and_copies_differ() {
        let (mut a, mut b) = (Pendulum::new(2), Pendulum::new(2));
        let (oa, ob) = (a.reset(3), b.reset(3));
        assert_eq!(oa, ob);
        assert_ne!(oa[..3], oa[3..]);
    }

    #[test]
    fn angle_normalize_matches_floored_modulo() {
        assert!((angle_normalize(3.0 * PI) - -PI).abs() < 1e-12);
        assert!((angle_normalize(-0.5) - -0.5).abs() < 1e-15);
        assert!((angle_normalize(-3.5 * PI) - 0.5 * PI).abs() < 1e-12);
    }
}
