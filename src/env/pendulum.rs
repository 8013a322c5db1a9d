//! Gymnasium `Pendulum-v1`, exactly: the same dynamics, reward, bounds and 200-step limit.
//!
//! Gymnasium keeps the state in f64 and the action in f32; NumPy 2's promotion rules keep
//! `0.001 * u**2` and `3.0 * u` in f32. Both are reproduced: observations match Gymnasium's bit
//! for bit over 200 steps and rewards to 3e-11 (NumPy's SVML `sin` and glibc's differ in the last
//! bit now and then, and the state carries it), checked against a recording in `tests/pendulum_parity.rs`. Only the reset draw differs:
//! Gymnasium uses NumPy's PCG64, this uses the crate's own seeded generator.

use super::vectorized::{EnvCopy, Outcome, Vectorized};
use super::{BoxSpace, EnvEntry};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::f64::consts::PI;

/// The family's one task.
pub(super) const ENTRIES: &[EnvEntry] = &[ENTRY];

const ENTRY: EnvEntry = EnvEntry {
    name: "pendulum",
    discrete: false,
    docs: "environments/analytic.md",
    summary: "Gymnasium Pendulum-v1 (swing-up, 200 steps, 1-D torque)",
    defaults: || vec![("warmup_steps", json!(1000))],
    episode_limit: |_| MAX_EPISODE_STEPS as usize,
    keys: &[],
    metrics: &[],
    make: |_, n| Ok(Box::new(Pendulum::vectorized(n))),
};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;
pub const MAX_EPISODE_STEPS: u32 = 200;

/// One pendulum.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Pendulum {
    theta: f64,
    theta_dot: f64,
    steps: u32,
}

impl Pendulum {
    /// `num_envs` pendulums stepped together.
    pub fn vectorized(num_envs: usize) -> Vectorized<Self> {
        Vectorized::new(vec![Self::default(); num_envs])
    }

    /// Puts the pendulum in the given state (parity tests start from recorded states).
    pub fn set_state(&mut self, theta: f64, theta_dot: f64) {
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.steps = 0;
    }

    fn observe(&self, out: &mut [f32]) {
        out[0] = self.theta.cos() as f32;
        out[1] = self.theta.sin() as f32;
        out[2] = self.theta_dot as f32;
    }
}

/// `((x + pi) mod 2 pi) - pi` with NumPy's floored modulo.
fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Persist for Pendulum {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(self)
    }
}

impl EnvCopy for Pendulum {
    fn observation_space(&self) -> BoxSpace {
        let high = vec![1.0, 1.0, MAX_SPEED as f32];
        BoxSpace::new(high.iter().map(|h| -h).collect(), high)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -MAX_TORQUE, MAX_TORQUE)
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        self.theta = rng.random_range(-PI..PI);
        self.theta_dot = rng.random_range(-1.0..1.0);
        self.steps = 0;
        self.observe(obs);
    }

    /// One Gymnasium step.
    fn step(
        &mut self,
        action: &[f32],
        _: &mut ChaCha8Rng,
        obs: &mut [f32],
        _: &mut Vec<f64>,
    ) -> Outcome {
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let costs =
            angle_normalize(th).powi(2) + 0.1 * thdot * thdot + f64::from(0.001f32 * (u * u));
        let torque_term = f64::from(3.0f32 * u); // 3.0 / (m * l^2) * u, in f32 as NumPy does
        let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + torque_term / (M * L * L)) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        self.steps += 1;
        self.observe(obs);
        Outcome {
            reward: -costs,
            terminated: false,
            truncated: self.steps >= MAX_EPISODE_STEPS,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::VecEnv;

    #[test]
    fn truncates_at_200_and_resets() {
        let mut env = Pendulum::vectorized(2);
        env.reset(7);
        for t in 1..=MAX_EPISODE_STEPS {
            let step = env.step(&[0.5, -0.5]);
            assert_eq!(step.truncated, vec![t == MAX_EPISODE_STEPS; 2]);
            assert_eq!(step.terminated, vec![false; 2]);
            assert!(step.reward.iter().all(|r| *r <= 0.0 && *r >= -16.3));
        }
        assert!((0..2).all(|i| env.copy(i).steps == 0));
    }

    #[test]
    fn same_seed_same_states_and_copies_differ() {
        let (mut a, mut b) = (Pendulum::vectorized(2), Pendulum::vectorized(2));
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
