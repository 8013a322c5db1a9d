//! Exploration noise: Gaussian (TD3's default) or Ornstein-Uhlenbeck (the paper's Algorithm 1).

use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{NoiseKind, TrainConfig};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A linear schedule from `start` to `end` over `steps` (constant `start` when `steps` is 0),
/// counted from the end of warm-up: the scale of the actors' noise, and the epsilon critic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpsilonSchedule {
    pub start: f64,
    pub end: f64,
    pub steps: u64,
}

impl EpsilonSchedule {
    /// `eps_start` to `eps_end` over `eps_decay_steps`: the scale of the exploration noise.
    pub fn actor_noise(config: &TrainConfig) -> Self {
        Self {
            start: config.eps_start,
            end: config.eps_end,
            steps: config.eps_decay_steps,
        }
    }

    /// `selection_epsilon` to `selection_eps_end` over `selection_eps_decay_steps`.
    pub fn selection(config: &TrainConfig) -> Self {
        Self {
            start: config.selection_epsilon,
            end: config.selection_eps_end,
            steps: config.selection_eps_decay_steps,
        }
    }

    /// The value after `t` steps.
    pub fn at(&self, t: u64) -> f64 {
        if self.steps == 0 {
            return self.start;
        }
        let progress = (t as f64 / self.steps as f64).min(1.0);
        self.start + (self.end - self.start) * progress
    }
}

/// Per-copy exploration noise in the agent's [-1, 1] action space.
pub struct Exploration {
    kind: NoiseKind,
    sigma: f64,
    theta: f64,
    /// OU state, one row per env copy (grown on first use).
    state: Vec<f64>,
    act_dim: usize,
}

impl Persist for Exploration {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.state)
    }
}

impl Exploration {
    pub fn new(config: &TrainConfig, act_dim: usize) -> Self {
        let sigma = match config.noise {
            NoiseKind::Gaussian => config.expl_noise,
            NoiseKind::Ou => config.ou_sigma,
        };
        Self {
            kind: config.noise,
            sigma,
            theta: config.ou_theta,
            state: Vec::new(),
            act_dim,
        }
    }

    /// Adds scaled noise to `actions` (row-major) and clips to [-1, 1].
    pub fn perturb(&mut self, actions: &mut [f32], scale: f64, rng: &mut ChaCha8Rng) {
        if scale == 0.0 {
            return;
        }
        if self.state.len() != actions.len() {
            self.state = vec![0.0; actions.len()];
        }
        for (a, x) in actions.iter_mut().zip(self.state.iter_mut()) {
            let z: f64 = rng.sample(StandardNormal);
            let n = match self.kind {
                NoiseKind::Gaussian => self.sigma * z,
                NoiseKind::Ou => {
                    *x += -self.theta * *x + self.sigma * z;
                    *x
                }
            };
            *a = (f64::from(*a) + scale * n).clamp(-1.0, 1.0) as f32;
        }
    }

    /// Restarts the OU process of the copies whose episode ended.
    pub fn reset(&mut self, done: &[bool]) {
        for (i, _) in done.iter().enumerate().filter(|(_, d)| **d) {
            if let Some(row) = self.state.get_mut(i * self.act_dim..(i + 1) * self.act_dim) {
                row.fill(0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn schedules_decay_linearly_then_hold() {
        let config = TrainConfig {
            eps_start: 1.0,
            eps_end: 0.0,
            eps_decay_steps: 100,
            selection_epsilon: 0.5,
            ..TrainConfig::default()
        };
        let noise = EpsilonSchedule::actor_noise(&config);
        assert_eq!([noise.at(0), noise.at(50), noise.at(1000)], [1.0, 0.5, 0.0]);
        let constant = EpsilonSchedule::selection(&config);
        assert_eq!([constant.at(0), constant.at(10_000)], [0.5, 0.5]);
    }

    #[test]
    fn gaussian_noise_has_the_configured_spread_and_zero_scale_is_exact() {
        let config = TrainConfig::default();
        let mut noise = Exploration::new(&config, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut a = vec![0.0f32; 20_000];
        noise.perturb(&mut a, 0.0, &mut rng);
        assert!(a.iter().all(|x| *x == 0.0));
        noise.perturb(&mut a, 1.0, &mut rng);
        let var = a.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>() / a.len() as f64;
        assert!((var.sqrt() - 0.1).abs() < 0.005, "std {}", var.sqrt());
    }

    #[test]
    fn ou_noise_is_correlated_and_resets() {
        let config = TrainConfig {
            noise: NoiseKind::Ou,
            ..TrainConfig::default()
        };
        let mut noise = Exploration::new(&config, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut trace = Vec::new();
        for _ in 0..2000 {
            let mut a = [0.0f32];
            noise.perturb(&mut a, 1.0, &mut rng);
            trace.push(f64::from(a[0]));
        }
        let lag1: f64 = trace.windows(2).map(|w| w[0] * w[1]).sum::<f64>();
        let lag0: f64 = trace.iter().map(|x| x * x).sum::<f64>();
        assert!(lag1 / lag0 > 0.7, "OU autocorrelation {}", lag1 / lag0);
        noise.reset(&[true]);
        assert_eq!(noise.state, vec![0.0]);
    }
}
