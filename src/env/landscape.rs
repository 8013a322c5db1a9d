//! The landscape lab (SPEC 2b): a one-step task with a known multimodal reward.
//!
//! r(s, a) = max_k h_k(s) * exp(-|a - c_k(s)|^2 / (2 w_k^2)). Bump 0 is narrow and high (the
//! global optimum), the others wide and low (local optima), so gradient ascent on a good critic
//! from most starting actions ends on a local optimum. Centres stay strictly inside the action
//! box, so the best reward of a state is exactly max_k h_k(s), for any action dimension.

use super::vectorized::{EnvCopy, Outcome, Vectorized};
use super::{BoxSpace, EnvEntry, EnvError};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{TrainConfig, check, params};
use crate::metrics;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::json;
use std::sync::Arc;

/// The family's one task.
pub(super) const ENTRIES: &[EnvEntry] = &[ENTRY];

const ENTRY: EnvEntry = EnvEntry {
    name: "landscape",
    discrete: false,
    docs: "environments/analytic.md",
    summary: "one-step multimodal reward with a known optimum; records normalized regret",
    defaults: || vec![("warmup_steps", json!(1000)), ("eval_episodes", json!(200))],
    episode_limit: |_| 1,
    keys: &[LandscapeSettings::KEYS],
    metrics: &[metrics::Writes::always(metrics::REGRET)],
    make: |config, n| Ok(Box::new(Landscape::vectorized(params_of(config)?, n))),
};

params! {
    /// What draws the landscape: its seed, its action dimension and its bumps.
    pub struct LandscapeSettings {
        landscape_seed: u64 = 0, check::count,
            "`landscape`: the seed of the reward function (independent of the run seed)";
        landscape_dim: usize = 2, check::positive_count, "`landscape`: the action dimension";
        landscape_bumps: usize = 8, bumps_check,
            "`landscape`: the reward's bumps (one narrow and high, the others wide and low)";
    }
}

fn bumps_check(value: &serde_json::Value) -> Result<(), String> {
    match value.as_u64() {
        Some(n) if (6..=10).contains(&n) => Ok(()),
        _ => Err("must be in 6..=10".into()),
    }
}

pub const STATE_DIM: usize = 4;
const CENTRE_SCALE: f64 = 0.85;
const HEIGHT_WOBBLE: f64 = 0.05;
const NARROW_WIDTH: f64 = 0.1;

/// One bump: centre 0.85 tanh(W s + b), height base + 0.05 sin(v . s + phase), fixed width.
#[derive(Debug, Clone)]
struct Bump {
    centre_weight: Vec<f64>, // action_dim x STATE_DIM, row-major
    centre_bias: Vec<f64>,
    height_base: f64,
    height_dir: [f64; STATE_DIM],
    height_phase: f64,
    width: f64,
}

/// The reward function of one landscape, fixed by `landscape_seed`.
#[derive(Debug, Clone)]
pub struct LandscapeParams {
    action_dim: usize,
    bumps: Vec<Bump>,
}

impl LandscapeParams {
    pub fn generate(seed: u64, action_dim: usize, bumps: usize) -> Result<Self, EnvError> {
        let invalid = |message: String| EnvError::Invalid {
            env: "landscape".into(),
            message,
        };
        if !(6..=10).contains(&bumps) {
            return Err(invalid(format!(
                "landscape_bumps must be in 6..=10, got {bumps}"
            )));
        }
        if action_dim == 0 {
            return Err(invalid("landscape_dim must be at least 1".into()));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let normal = Normal::new(0.0, 0.6).unwrap();
        let bumps = (0..bumps)
            .map(|k| {
                let narrow = k == 0;
                Bump {
                    centre_weight: (0..action_dim * STATE_DIM)
                        .map(|_| normal.sample(&mut rng))
                        .collect(),
                    centre_bias: (0..action_dim)
                        .map(|_| rng.random_range(-1.2..1.2))
                        .collect(),
                    height_base: if narrow {
                        1.0
                    } else {
                        rng.random_range(0.35..0.6)
                    },
                    height_dir: std::array::from_fn(|_| rng.random_range(-2.0..2.0)),
                    height_phase: rng.random_range(0.0..std::f64::consts::TAU),
                    width: if narrow {
                        NARROW_WIDTH
                    } else {
                        rng.random_range(0.25..0.45)
                    },
                }
            })
            .collect();
        Ok(Self { action_dim, bumps })
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn height(bump: &Bump, s: &[f32]) -> f64 {
        let dot: f64 = bump
            .height_dir
            .iter()
            .zip(s)
            .map(|(v, x)| v * f64::from(*x))
            .sum();
        bump.height_base + HEIGHT_WOBBLE * (dot + bump.height_phase).sin()
    }

    fn centre(&self, bump: &Bump, s: &[f32], out: &mut [f64]) {
        for (j, c) in out.iter_mut().enumerate() {
            let row = &bump.centre_weight[j * STATE_DIM..(j + 1) * STATE_DIM];
            let z: f64 = row.iter().zip(s).map(|(w, x)| w * f64::from(*x)).sum();
            *c = CENTRE_SCALE * (z + bump.centre_bias[j]).tanh();
        }
    }

    /// The reward of action `a` in state `s`.
    pub fn reward(&self, s: &[f32], a: &[f32]) -> f64 {
        let mut centre = vec![0.0; self.action_dim];
        self.bumps
            .iter()
            .map(|bump| {
                self.centre(bump, s, &mut centre);
                let dist2: f64 = centre
                    .iter()
                    .zip(a)
                    .map(|(c, x)| (f64::from(*x) - c).powi(2))
                    .sum();
                Self::height(bump, s) * (-dist2 / (2.0 * bump.width * bump.width)).exp()
            })
            .fold(f64::MIN, f64::max)
    }

    /// The best reward reachable in state `s`, and the action that reaches it.
    pub fn optimum(&self, s: &[f32]) -> (f64, Vec<f64>) {
        let best = self
            .bumps
            .iter()
            .max_by(|x, y| Self::height(x, s).total_cmp(&Self::height(y, s)))
            .expect("at least six bumps");
        let mut centre = vec![0.0; self.action_dim];
        self.centre(best, s, &mut centre);
        (Self::height(best, s), centre)
    }

    /// Normalized regret (best - reached) / best of action `a` in state `s`.
    pub fn regret(&self, s: &[f32], a: &[f32]) -> f64 {
        let best = self.optimum(s).0;
        (best - self.reward(s, a)) / best
    }
}

/// One copy: the state the next action is taken in, and the landscape every copy shares.
pub struct Landscape {
    params: Arc<LandscapeParams>,
    state: [f32; STATE_DIM],
}

impl Landscape {
    /// `num_envs` copies of the landscape `params`.
    pub fn vectorized(params: LandscapeParams, num_envs: usize) -> Vectorized<Self> {
        let params = Arc::new(params);
        Vectorized::new(
            (0..num_envs)
                .map(|_| Self {
                    params: params.clone(),
                    state: [0.0; STATE_DIM],
                })
                .collect(),
        )
    }

    pub fn params(&self) -> &LandscapeParams {
        &self.params
    }
}

impl Persist for Landscape {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.state)
    }
}

/// Every episode is one step: its reward, then a fresh state.
impl EnvCopy for Landscape {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(STATE_DIM, -1.0, 1.0)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(self.params.action_dim, -1.0, 1.0)
    }
    fn metric_names(&self) -> &'static [&'static str] {
        &[metrics::REGRET.name]
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        for x in &mut self.state {
            *x = rng.random_range(-1.0..1.0);
        }
        obs.copy_from_slice(&self.state);
    }

    /// The observation reached is the state itself: the episode ends where it began.
    fn step(
        &mut self,
        action: &[f32],
        _: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome {
        let reward = self.params.reward(&self.state, action);
        let best = self.params.optimum(&self.state).0;
        metrics.push((best - reward) / best);
        obs.copy_from_slice(&self.state);
        Outcome {
            reward,
            terminated: true,
            truncated: false,
        }
    }
}

/// Builds the landscape of a resolved config (for probes and tests).
pub fn params_of(config: &TrainConfig) -> Result<LandscapeParams, EnvError> {
    let settings = LandscapeSettings::of(config);
    LandscapeParams::generate(
        settings.landscape_seed,
        settings.landscape_dim,
        settings.landscape_bumps,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::VecEnv;

    fn lab() -> LandscapeParams {
        LandscapeParams::generate(0, 2, 8).unwrap()
    }

    #[test]
    fn optimum_is_the_narrow_bump_and_no_grid_point_beats_it() {
        let p = lab();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let s: Vec<f32> = (0..STATE_DIM)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let (best, at) = p.optimum(&s);
            let at32: Vec<f32> = at.iter().map(|x| *x as f32).collect();
            assert!((p.reward(&s, &at32) - best).abs() < 1e-6);
            assert!(best > 0.9, "narrow bump is the global one");
            for i in 0..=80 {
                for j in 0..=80 {
                    let a = [i as f32 / 40.0 - 1.0, j as f32 / 40.0 - 1.0];
                    assert!(p.reward(&s, &a) <= best + 1e-12);
                }
            }
        }
    }

    #[test]
    fn has_several_local_optima() {
        // Gradient-free hill climbing from a grid of starts ends on more than one bump.
        let p = lab();
        let s = [0.1f32, -0.3, 0.5, 0.2];
        let mut peaks: Vec<f64> = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                let mut a = [i as f32 / 4.5 - 1.0, j as f32 / 4.5 - 1.0];
                for _ in 0..400 {
                    let here = p.reward(&s, &a);
                    let moves = [[0.01, 0.0], [-0.01, 0.0], [0.0, 0.01], [0.0, -0.01]];
                    let best = moves
                        .iter()
                        .map(|m| [a[0] + m[0], a[1] + m[1]])
                        .max_by(|x, y| p.reward(&s, x).total_cmp(&p.reward(&s, y)))
                        .unwrap();
                    if p.reward(&s, &best) <= here {
                        break;
                    }
                    a = best;
                }
                let v = p.reward(&s, &a);
                if peaks.iter().all(|q| (q - v).abs() > 1e-3) {
                    peaks.push(v);
                }
            }
        }
        assert!(peaks.len() >= 3, "local optima found: {peaks:?}");
    }

    #[test]
    fn one_step_episodes_report_regret() {
        let mut env = Landscape::vectorized(lab(), 3);
        let obs = env.reset(5);
        let step = env.step(&[0.0; 6]);
        assert_eq!(step.final_obs, obs);
        assert_eq!(step.terminated, vec![true; 3]);
        for i in 0..3 {
            let r = step.metrics[i];
            assert!((0.0..=1.0).contains(&r));
            let s = &obs[i * STATE_DIM..(i + 1) * STATE_DIM];
            assert!((p_regret(&env, s) - r).abs() < 1e-12);
        }
        assert_ne!(step.obs, obs);
    }

    fn p_regret(env: &Vectorized<Landscape>, s: &[f32]) -> f64 {
        env.copy(0).params().regret(s, &[0.0, 0.0])
    }

    #[test]
    fn bump_count_is_validated() {
        assert!(LandscapeParams::generate(0, 2, 5).is_err());
        assert!(LandscapeParams::generate(0, 2, 11).is_err());
    }
}
