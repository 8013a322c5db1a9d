//! Tasks with a large discrete action set: each copy is one `DiscreteTask` that takes items,
//! the copies share the action set, and every row an agent sends stands for its nearest item.

use super::vectorized::{EnvCopy, Outcome, Vectorized};
use super::{ActionSet, BoxSpace};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{TaskVariant, check, params};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

params! {
    /// What both discrete families read: the seed of the task itself, and whose definition of
    /// it a job runs (the paper's or the authors' code).
    pub struct TaskParams {
        task_seed: u64 = 0, check::count,
            "discrete tasks: seed of the task itself (Mine World's tools, RecSim's items, the representations' noise), independent of the run seed";
        task_variant: TaskVariant = TaskVariant::Paper, check::type_only,
            "`mine` and the synthetic `recsim*` tasks: the paper's text (SPEC section 3), or `\"authors\"`, the authors' code (below)";
    }
}

/// One copy of a discrete-action task; `Persist` saves its episode's state.
pub trait DiscreteTask: Send + Persist {
    /// Names of the per-step metrics `step` writes, in order.
    const METRICS: &'static [&'static str] = &[];
    /// Those of `METRICS` summed over an episode instead of averaged.
    const SUMMED: &'static [&'static str] = &[];
    fn obs_dim(&self) -> usize;
    /// Starts an episode, writing its first observation.
    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]);
    /// Takes action `item`, writing the next observation and `METRICS.len()` metrics.
    fn step(
        &mut self,
        item: usize,
        rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome;
}

/// A discrete task as an `EnvCopy`: representations in, their items to the task.
pub struct Items<T> {
    task: T,
    set: Arc<ActionSet>,
    /// Observations lie in [low, high].
    bounds: (f32, f32),
}

/// `num_envs` copies of a discrete task sharing `set`, observations in [obs_low, obs_high].
pub type DiscreteEnv<T> = Vectorized<Items<T>>;

/// The copies `tasks` as one env.
pub fn vectorize<T: DiscreteTask>(
    tasks: Vec<T>,
    set: Arc<ActionSet>,
    obs_low: f32,
    obs_high: f32,
) -> DiscreteEnv<T> {
    Vectorized::new(
        tasks
            .into_iter()
            .map(|task| Items {
                task,
                set: set.clone(),
                bounds: (obs_low, obs_high),
            })
            .collect(),
    )
}

impl<T: DiscreteTask> Persist for Items<T> {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.task.persist(snapshot)
    }
}

impl<T: DiscreteTask> EnvCopy for Items<T> {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(self.task.obs_dim(), self.bounds.0, self.bounds.1)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(self.set.dim(), -1.0, 1.0)
    }
    fn action_set(&self) -> Option<Arc<ActionSet>> {
        Some(self.set.clone())
    }
    fn metric_names(&self) -> &'static [&'static str] {
        T::METRICS
    }
    fn summed_metrics(&self) -> &'static [&'static str] {
        T::SUMMED
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        self.task.reset(rng, obs);
    }
    fn step(
        &mut self,
        action: &[f32],
        rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome {
        self.task.step(self.set.item_of(action), rng, obs, metrics)
    }
}
