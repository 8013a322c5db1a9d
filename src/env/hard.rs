//! "Hard" MuJoCo variants (SPEC section 2): regions of validity in action space.
//!
//! Actions are scaled to [0, 1]^n by the actuators' ctrlrange. 33 n ball centres are the first
//! draws of NumPy's legacy `RandomState(123).random_sample((33 n, n))` (MT19937, so the regions
//! are the authors'); each ball has volume 0.6 / 33 times a per-task multiplier. An action
//! outside every ball is not executed: the simulator steps with zero control and the reward is
//! `invalid_reward`. The pendulums' first step of an episode is always valid.

use super::mujoco::{Mujoco, Task, defaults_of, outcome};
use super::vectorized::{EnvCopy, Outcome, Vectorized};
use super::{BoxSpace, EnvEntry, EnvError, VecEnv};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{check, params};
use crate::metrics;
use rand_chacha::ChaCha8Rng;
use rand_mt::Mt;
use std::f64::consts::PI;
use std::sync::Arc;

pub const CENTRE_SEED: u32 = 123;

/// NumPy's `random_sample`: a 53-bit double from two 32-bit MT19937 outputs.
fn random_sample(mt: &mut Mt) -> f64 {
    let a = mt.next_u32() >> 5;
    let b = mt.next_u32() >> 6;
    (f64::from(a) * 67_108_864.0 + f64::from(b)) / 9_007_199_254_740_992.0
}

/// The per-task multiplier of the ball volume.
pub fn volume_multiplier(task: Task) -> f64 {
    match task {
        Task::Hopper => 1.65,
        Task::Walker2d | Task::HalfCheetah => 1.0,
        Task::Ant => 0.5,
        Task::Humanoid => 20.0,
        Task::InvertedPendulum | Task::InvertedDoublePendulum => 3.0,
    }
}

/// The valid regions of an n-dimensional action space.
#[derive(Debug, Clone)]
pub struct Regions {
    dim: usize,
    /// 33 n centres in [0, 1]^n, row-major.
    pub centres: Vec<f64>,
    pub radius: f64,
}

impl Regions {
    pub fn new(dim: usize, multiplier: f64) -> Self {
        let mut mt = Mt::new(CENTRE_SEED);
        let centres = (0..33 * dim * dim)
            .map(|_| random_sample(&mut mt))
            .collect();
        let volume = 0.6 / 33.0 * multiplier;
        // V = pi^(n/2) / Gamma(n/2 + 1) r^n
        let n = dim as f64;
        let unit_ball = PI.powf(n / 2.0) / statrs::function::gamma::gamma(n / 2.0 + 1.0);
        Self {
            dim,
            centres,
            radius: (volume / unit_ball).powf(1.0 / n),
        }
    }

    /// Whether a point of [0, 1]^n lies within the radius of some centre.
    pub fn contains(&self, point: &[f64]) -> bool {
        let r2 = self.radius * self.radius;
        self.centres.chunks_exact(self.dim).any(|c| {
            c.iter()
                .zip(point)
                .map(|(c, p)| (c - p) * (c - p))
                .sum::<f64>()
                <= r2
        })
    }
}

/// One simulator of a task with its regions of validity.
pub struct Hard {
    inner: Mujoco,
    regions: Arc<Regions>,
    invalid_reward: f64,
    zeros: Vec<f32>,
}

impl Hard {
    /// `num_envs` simulators of `task`, sharing one set of regions.
    pub fn vectorized(
        task: Task,
        num_envs: usize,
        invalid_reward: f64,
    ) -> Result<Vectorized<Self>, EnvError> {
        let sims = (0..num_envs)
            .map(|_| Mujoco::new(task))
            .collect::<Result<Vec<_>, _>>()?;
        let dim = sims[0].action_space().dim();
        let regions = Arc::new(Regions::new(dim, volume_multiplier(task)));
        let copies = sims
            .into_iter()
            .map(|inner| Self {
                inner,
                regions: regions.clone(),
                invalid_reward,
                zeros: vec![0.0; dim],
            })
            .collect();
        Ok(Vectorized::new(copies))
    }

    pub fn regions(&self) -> &Regions {
        &self.regions
    }

    /// Whether `action` (in the env's bounds) is valid right now.
    fn is_valid(&self, action: &[f32]) -> bool {
        if self.inner.task().is_pendulum() && self.inner.episode_steps() == 0 {
            return true;
        }
        let space = self.inner.action_space();
        let unit: Vec<f64> = action
            .iter()
            .enumerate()
            .map(|(j, a)| f64::from(a - space.low[j]) / f64::from(space.high[j] - space.low[j]))
            .collect();
        self.regions.contains(&unit)
    }
}

/// Only the simulator holds state: validity is decided afresh at every step.
impl Persist for Hard {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.inner.persist(snapshot)
    }
}

impl EnvCopy for Hard {
    fn observation_space(&self) -> BoxSpace {
        self.inner.observation_space()
    }
    fn action_space(&self) -> BoxSpace {
        self.inner.action_space()
    }
    fn metric_names(&self) -> &'static [&'static str] {
        &[metrics::VALID_ACTION.name]
    }
    fn valid_action(&self, action: &[f32]) -> Option<bool> {
        Some(self.is_valid(action))
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        self.inner.reset(rng, obs);
    }
    fn step(
        &mut self,
        action: &[f32],
        _: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome {
        let valid = self.is_valid(action);
        metrics.push(if valid { 1.0 } else { 0.0 });
        if valid {
            return outcome(self.inner.step_copy(action, action), obs);
        }
        let (observation, _, terminated, truncated) =
            self.inner.step_copy(&self.zeros, &self.zeros);
        outcome(
            (observation, self.invalid_reward, terminated, truncated),
            obs,
        )
    }
}

fn make(name: &str, num_envs: usize, invalid_reward: f64) -> Result<Box<dyn VecEnv>, EnvError> {
    let task = Task::from_name(name.trim_end_matches("-hard")).expect("registered names are tasks");
    Ok(Box::new(Hard::vectorized(task, num_envs, invalid_reward)?))
}

params! {
    /// What a step whose action was invalid pays.
    pub struct HardParams {
        invalid_reward: f64 = -10.0, check::finite,
            "`*-hard` tasks: the reward of a step whose action was invalid";
    }
}

macro_rules! entries {
    ($($name:literal),* $(,)?) => {
        pub(super) const ENTRIES: &[EnvEntry] = &[$(
            EnvEntry {
                name: $name,
                discrete: false,
                docs: "environments/mujoco.md",
                summary: "Hard variant: actions outside the valid regions become zero control, reward invalid_reward",
                defaults: || defaults_of($name),
                episode_limit: |_| super::mujoco::MAX_EPISODE_STEPS as usize,
                keys: &[HardParams::KEYS],
                metrics: &[
                    metrics::Writes::always(metrics::VALID_ACTION),
                    metrics::Writes::when(metrics::INVALID_SHARE, "methods with a list of 2 to 16 proposals"),
                ],
                make: |config, n| make($name, n, HardParams::of(config).invalid_reward),
            },
        )*];
    };
}

entries!(
    "hopper-hard",
    "walker2d-hard",
    "halfcheetah-hard",
    "ant-hard",
    "humanoid-hard",
    "invertedpendulum-hard",
    "inverteddoublependulum-hard",
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_centre_is_numpys() {
        let regions = Regions::new(3, 1.65);
        assert_eq!(regions.centres[0], 0.6964691855978616);
        assert_eq!(regions.centres.len(), 33 * 3 * 3);
    }

    #[test]
    fn ball_volume_is_as_specified() {
        // 2-D: pi r^2 = 0.6 / 33 * m.
        let regions = Regions::new(2, 2.0);
        assert!((PI * regions.radius.powi(2) - 0.6 / 33.0 * 2.0).abs() < 1e-12);
        // 1-D: the "ball" is an interval of length 2r.
        let regions = Regions::new(1, 3.0);
        assert!((2.0 * regions.radius - 0.6 / 33.0 * 3.0).abs() < 1e-12);
    }
}
