//! Environments: a vectorized, seeded interface and the crate's task families.
//!
//! Every task is stepped as `num_envs` copies at once (the paper's parallel processes). Copies
//! reset themselves when an episode ends; the observation that ended the episode is handed back
//! separately so that a replay buffer can store the true final state of a truncated episode.

// The parts the families share; the families themselves are declared by `families!`.
mod action_set;
mod discrete;
mod vectorized;

/// Declares each family's module (a file or folder of `src/env/` whose `ENTRIES` are its
/// tasks) and lists them in `FAMILIES`.
macro_rules! families {
    ($($family:ident,)*) => {
        $(mod $family;)*

        /// Every task of the crate, by family.
        const FAMILIES: &[&[EnvEntry]] = &[$($family::ENTRIES),*];
    };
}

// Every family of tasks of the crate: a new family is one file plus one line here.
families! {
    pendulum,
    landscape,
    mujoco,
    hard,
    mine,
    recsim,
}

pub use action_set::ActionSet;
pub use discrete::{DiscreteEnv, DiscreteTask, Items, TaskParams};
pub use hard::{Hard, HardParams, Regions, volume_multiplier};
pub use landscape::{Landscape, LandscapeParams, LandscapeSettings};
pub use mine::{Layout, MineParams, MineWorld, Rewards, Rules, Tool};
pub use mujoco::{Mujoco, Task, assets_dir};
pub use pendulum::Pendulum;
pub use recsim::{
    ClickModel, ItemCatalog, KnnIndex, KnnParams, MovieLens, MovieLensParams, RecSim,
    SyntheticParams, UserModel, UserParams,
};
pub use vectorized::{EnvCopy, Outcome, Vectorized};

use crate::checkpoint::Persist;
use crate::config::{self, Checked, Key, TrainConfig};
use crate::metrics::Writes;
use crate::registry::Entry;
use crate::streams::EnvStream;
use serde_json::Value;
use std::sync::Arc;
use thiserror::Error;

/// Errors from building an environment.
#[derive(Debug, Error)]
pub enum EnvError {
    #[error("unknown env `{name}`{hint}; known envs: {known}")]
    Unknown {
        name: String,
        /// A "did you mean" for the closest known env, or empty.
        hint: String,
        known: String,
    },
    #[error("env `{env}`: {message}")]
    Invalid { env: String, message: String },
}

/// An axis-aligned box of `f32` values, the observation and action spaces of continuous tasks.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    pub low: Vec<f32>,
    pub high: Vec<f32>,
}

impl BoxSpace {
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Self {
        assert_eq!(low.len(), high.len(), "box bounds of different lengths");
        assert!(
            low.iter().zip(&high).all(|(l, h)| l <= h),
            "box low above high"
        );
        Self { low, high }
    }

    pub fn uniform(dim: usize, low: f32, high: f32) -> Self {
        Self::new(vec![low; dim], vec![high; dim])
    }

    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Maps a point of [-1, 1]^dim (where agents act) affinely onto this box, clipping first.
    pub fn from_unit(&self, unit: &[f32], out: &mut [f32]) {
        let d = self.dim();
        for (i, (u, o)) in unit.iter().zip(out.iter_mut()).enumerate() {
            let (l, h) = (self.low[i % d], self.high[i % d]);
            *o = l + (u.clamp(-1.0, 1.0) + 1.0) * 0.5 * (h - l);
        }
    }
}

/// What one step of all copies returns. Flat vectors are row-major, one row per copy.
#[derive(Debug, Clone, Default)]
pub struct Step {
    /// Next observation of every copy; for a copy whose episode ended, the first observation
    /// of its new episode.
    pub obs: Vec<f32>,
    /// The observation reached by this step, before any reset: what a replay buffer stores.
    pub final_obs: Vec<f32>,
    /// Rewards in f64, as Gymnasium returns them (parity is checked to 1e-9).
    pub reward: Vec<f64>,
    /// The episode ended in a terminal state: no bootstrapping through it.
    pub terminated: Vec<bool>,
    /// The episode was cut by the time limit: bootstrap through it.
    pub truncated: Vec<bool>,
    /// Per-step task metrics, `metric_names().len()` per copy (e.g. normalized regret).
    pub metrics: Vec<f64>,
}

impl Step {
    pub fn done(&self, i: usize) -> bool {
        self.terminated[i] || self.truncated[i]
    }
}

/// N copies of one task, stepped together, each seeded from the seed given to `reset`.
///
/// `Persist` saves every copy's state and generator (a checkpoint resumes mid-episode).
pub trait VecEnv: Send + Persist {
    fn num_envs(&self) -> usize;
    fn observation_space(&self) -> &BoxSpace;
    /// Continuous action space; agents act in [-1, 1]^dim and the trainer maps onto it.
    /// Discrete tasks: the representation space [-1, 1]^d of their action set.
    fn action_space(&self) -> &BoxSpace;
    /// Discrete tasks: the items, whose representations `step` receives (any other vector
    /// stands for its nearest item).
    fn action_set(&self) -> Option<Arc<ActionSet>> {
        None
    }
    /// What `step` takes for agent actions in [-1, 1]^dim: the action space's own bounds.
    fn env_actions(&self, unit: &[f32], out: &mut [f32]) {
        self.action_space().from_unit(unit, out);
    }
    /// Names of the per-step metrics the task reports (averaged per episode by the trainer).
    fn metric_names(&self) -> &[&'static str] {
        &[]
    }
    /// Those of `metric_names` summed over an episode instead of averaged (e.g. success).
    fn summed_metrics(&self) -> &[&'static str] {
        &[]
    }
    /// Resets every copy; copy i draws from `streams::env_copy(seed, i, stream)`.
    fn reset_on(&mut self, seed: u64, stream: EnvStream) -> Vec<f32>;
    /// Resets a training env: `reset_on(seed, EnvStream::Training)`.
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.reset_on(seed, EnvStream::Training)
    }
    /// Steps every copy with `actions` (row-major, in the action space's own bounds).
    fn step(&mut self, actions: &[f32]) -> Step;
    /// Tasks with invalid regions: whether each copy would execute its row of `actions` (in
    /// the action space's own bounds) if stepped now; `None` where every action is valid.
    fn valid_actions(&self, _actions: &[f32]) -> Option<Vec<bool>> {
        None
    }
}

/// How a task family is named, built and tuned by default.
#[derive(Clone, Copy)]
pub struct EnvEntry {
    pub name: &'static str,
    /// Whether the task has a discrete action set (`VecEnv::action_set`).
    pub discrete: bool,
    /// The family's page in the book, relative to `docs/` (`environments/NAME.md`), or empty:
    /// the generated registry page links it.
    pub docs: &'static str,
    pub summary: &'static str,
    /// Hyperparameter defaults of this task, over the global ones (e.g. a shorter warm-up).
    pub defaults: fn() -> Vec<(&'static str, Value)>,
    /// The most steps an episode of this task can last under `config` (cost estimates).
    pub episode_limit: fn(&TrainConfig) -> usize,
    /// The task's own keys, declared in its file as typed parameters (`config::params!`,
    /// whose `KEYS` these are) and read as them: the report labels a job by the keys its
    /// method and task read.
    pub keys: &'static [&'static [Key]],
    /// The metrics the task writes at every evaluation (`metric_names`): the metric
    /// reference's "written by" column comes from these.
    pub metrics: &'static [Writes],
    pub make: MakeEnv,
}

impl EnvEntry {
    /// The keys the task reads beyond the run and TD3 base keys.
    pub fn key_names(&self) -> Vec<&'static str> {
        self.declared().map(|k| k.name).collect()
    }

    /// The declarations of the task's own keys.
    pub fn declared(&self) -> impl Iterator<Item = Key> + '_ {
        self.keys.iter().flat_map(|group| group.iter().copied())
    }
}

/// Builds `n` copies of a task from a resolved config.
pub type MakeEnv = fn(&TrainConfig, usize) -> Result<Box<dyn VecEnv>, EnvError>;

/// The built-in tasks, family by family.
pub fn built_in() -> impl Iterator<Item = &'static EnvEntry> {
    FAMILIES.iter().flat_map(|family| family.iter())
}

/// The built-in families of tasks, each a file of `src/env/` (tests run one task of each).
pub fn families() -> impl Iterator<Item = &'static [EnvEntry]> {
    FAMILIES.iter().copied()
}

impl Entry for EnvEntry {
    const KIND: &'static str = "env";

    fn name(&self) -> &'static str {
        self.name
    }

    fn declared(&self) -> impl Iterator<Item = Key> + '_ {
        EnvEntry::declared(self)
    }
}

impl EnvEntry {
    /// Checks the values `config` sets for the task's own keys, by the task's declarations.
    pub fn check(&self, config: &TrainConfig) -> Result<(), EnvError> {
        config::check_declared(config, &self.declared().collect::<Vec<_>>()).map_err(|e| {
            EnvError::Invalid {
                env: self.name.to_string(),
                message: e.to_string(),
            }
        })
    }

    /// Builds `num_envs` copies of the task configured by `config`, after its own keys' checks.
    pub fn build(&self, config: &Checked, num_envs: usize) -> Result<Box<dyn VecEnv>, EnvError> {
        self.check(config)?;
        (self.make)(config, num_envs)
    }
}

// The copies' seeds are one of the crate's random streams.
pub(crate) use crate::streams::copy_seed;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_unit_maps_corners_and_clips() {
        let space = BoxSpace::new(vec![-2.0, 0.0], vec![2.0, 10.0]);
        let mut out = [0.0; 4];
        space.from_unit(&[-1.0, 1.0, 0.0, 3.0], &mut out);
        assert_eq!(out, [-2.0, 10.0, 0.0, 10.0]);
    }
}
