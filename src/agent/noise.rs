//! Exploration noise: Gaussian (TD3's default) or Ornstein-Uhlenbeck (the paper's Algorithm 1),
//! and the size of the noise it actually applied (`exploration_noise`).

use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{NoiseKind, OuScale, TrainConfig};
use crate::metrics;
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
    ou_scale: OuScale,
    sigma: f64,
    theta: f64,
    /// OU state, one row per env copy (grown on first use).
    state: Vec<f64>,
    act_dim: usize,
    /// |change| the noise made to action coordinates (after clipping), and how many
    /// coordinates it perturbed, since the last `report`.
    applied: f64,
    coordinates: u64,
}

impl Persist for Exploration {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.state)?;
        snapshot.value(&mut self.applied)?;
        snapshot.value(&mut self.coordinates)
    }
}

impl Exploration {
    /// What exploration writes at each evaluation.
    pub const METRICS: &'static [metrics::Writes] =
        &[metrics::Writes::always(metrics::EXPLORATION_NOISE)];

    pub fn new(config: &TrainConfig, act_dim: usize) -> Self {
        let sigma = match config.noise {
            NoiseKind::Gaussian => config.expl_noise,
            NoiseKind::Ou => config.ou_sigma,
        };
        Self {
            kind: config.noise,
            ou_scale: config.ou_scale,
            sigma,
            theta: config.ou_theta,
            state: Vec::new(),
            act_dim,
            applied: 0.0,
            coordinates: 0,
        }
    }

    /// Adds noise at epsilon `scale` to `actions` (row-major) and clips to [-1, 1].
    pub fn perturb(&mut self, actions: &mut [f32], scale: f64, rng: &mut ChaCha8Rng) {
        if scale == 0.0 {
            return;
        }
        if self.state.len() != actions.len() {
            self.state = vec![0.0; actions.len()];
        }
        for (a, x) in actions.iter_mut().zip(self.state.iter_mut()) {
            let z: f64 = rng.sample(StandardNormal);
            let offset = match (self.kind, self.ou_scale) {
                (NoiseKind::Gaussian, _) => scale * (self.sigma * z),
                (NoiseKind::Ou, OuScale::Output) => {
                    *x += -self.theta * *x + self.sigma * z;
                    scale * *x
                }
                (NoiseKind::Ou, OuScale::Increment) => {
                    *x += (-self.theta * *x + self.sigma * z) * scale;
                    *x
                }
            };
            let before = *a;
            *a = (f64::from(before) + offset).clamp(-1.0, 1.0) as f32;
            self.applied += f64::from((*a - before).abs());
        }
        self.coordinates += actions.len() as u64;
    }

    /// `exploration_noise`: the mean |change| the processes made to an action coordinate since
    /// the last report (absent when they perturbed none), and they start counting again.
    pub fn report<'a>(
        processes: impl IntoIterator<Item = &'a mut Exploration>,
        out: &mut Vec<(String, f64)>,
    ) {
        let (mut applied, mut coordinates) = (0.0, 0);
        for p in processes {
            applied += std::mem::take(&mut p.applied);
            coordinates += std::mem::take(&mut p.coordinates);
        }
        if coordinates > 0 {
            out.push(metrics::EXPLORATION_NOISE.value(applied / coordinates as f64));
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

    /// The increment-scaled process x' = x (1 - theta eps) + sigma eps N has the stationary
    /// variance sigma^2 eps / (theta (2 - theta eps)): 0.380 at eps 1 and 0.0365 at eps 0.01
    /// (theta 0.15, sigma 0.2), where the output-scaled one keeps sigma / sqrt(theta (2 - theta))
    /// times eps: 0.0038.
    #[test]
    fn increment_scaled_ou_keeps_its_closed_form_spread() {
        let config = TrainConfig {
            noise: NoiseKind::Ou,
            ou_scale: OuScale::Increment,
            ..TrainConfig::default()
        };
        let (theta, sigma) = (config.ou_theta, config.ou_sigma);
        for eps in [1.0, 0.01] {
            // 512 independent coordinates, past 5 relaxation times 1 / (theta eps).
            let chains = 512;
            let burn_in = (5.0 / (theta * eps)) as usize;
            let mut noise = Exploration::new(&config, chains);
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut a = vec![0.0f32; chains];
            for _ in 0..burn_in {
                noise.perturb(&mut a, eps, &mut rng);
                a.fill(0.0);
            }
            let (mut sum_sq, mut n) = (0.0, 0usize);
            for _ in 0..burn_in {
                noise.perturb(&mut a, eps, &mut rng);
                sum_sq += noise.state.iter().map(|x| x * x).sum::<f64>();
                n += chains;
                a.fill(0.0);
            }
            let measured = (sum_sq / n as f64).sqrt();
            let closed = sigma * (eps / (theta * (2.0 - theta * eps))).sqrt();
            assert!(
                (measured / closed - 1.0).abs() < 0.05,
                "eps {eps}: std {measured}, closed form {closed}"
            );
        }
        let closed = |eps: f64| sigma * (eps / (theta * (2.0 - theta * eps))).sqrt();
        assert!((closed(1.0) - 0.380).abs() < 5e-4 && (closed(0.01) - 0.0365).abs() < 5e-4);
    }

    #[test]
    fn applied_noise_is_reported_after_clipping_and_then_reset() {
        let config = TrainConfig {
            expl_noise: 0.5,
            ..TrainConfig::default()
        };
        let mut noise = Exploration::new(&config, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut out = Vec::new();
        Exploration::report([&mut noise], &mut out);
        assert!(out.is_empty(), "nothing perturbed, nothing reported");
        let mut a = vec![0.0f32, 1.0, 0.0, 1.0];
        let before = a.clone();
        noise.perturb(&mut a, 0.5, &mut rng);
        let expected = a
            .iter()
            .zip(&before)
            .map(|(x, y)| f64::from((x - y).abs()))
            .sum::<f64>()
            / 4.0;
        // Coordinates at the bound moved by at most their distance inside it.
        assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)));
        Exploration::report([&mut noise], &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].0, metrics::EXPLORATION_NOISE.name);
        assert!((out[0].1 - expected).abs() < 1e-12 && expected > 0.0);
        out.clear();
        noise.perturb(&mut a, 0.0, &mut rng);
        Exploration::report([&mut noise], &mut out);
        assert!(out.is_empty(), "evaluation's zero scale is not exploration");
    }
}
