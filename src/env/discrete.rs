//! Tasks with a large discrete action set, vectorized: each copy is one `DiscreteTask`, the
//! copies share the action set, and every row an agent sends stands for one item.

use super::{ActionSet, BoxSpace, Step, VecEnv, copy_seed};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// What one step of one copy produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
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

/// `num_envs` copies of a discrete task, resetting themselves when an episode ends.
pub struct DiscreteEnv<T: DiscreteTask> {
    copies: Vec<T>,
    rngs: Vec<ChaCha8Rng>,
    obs: Vec<f32>,
    set: Arc<ActionSet>,
    observation_space: BoxSpace,
    action_space: BoxSpace,
}

impl<T: DiscreteTask> DiscreteEnv<T> {
    /// `copies` share `set`; observations lie in [obs_low, obs_high].
    pub fn new(copies: Vec<T>, set: Arc<ActionSet>, obs_low: f32, obs_high: f32) -> Self {
        let obs_dim = copies[0].obs_dim();
        Self {
            rngs: (0..copies.len())
                .map(|i| ChaCha8Rng::seed_from_u64(i as u64))
                .collect(),
            obs: vec![0.0; copies.len() * obs_dim],
            observation_space: BoxSpace::uniform(obs_dim, obs_low, obs_high),
            action_space: BoxSpace::uniform(set.dim(), -1.0, 1.0),
            copies,
            set,
        }
    }
}

impl<T: DiscreteTask> Persist for DiscreteEnv<T> {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.rngs)?;
        snapshot.value(&mut self.obs)?;
        self.copies.persist(snapshot)
    }
}

impl<T: DiscreteTask> VecEnv for DiscreteEnv<T> {
    fn num_envs(&self) -> usize {
        self.copies.len()
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }
    fn action_set(&self) -> Option<Arc<ActionSet>> {
        Some(self.set.clone())
    }
    /// Representations as they are: an affine map onto [-1, 1] keeps the bits of min-max
    /// scaled ones but can round arbitrary ones, and a rounded one costs a search over all
    /// items instead of the exact lookup.
    fn env_actions(&self, unit: &[f32], out: &mut [f32]) {
        out.copy_from_slice(unit);
    }
    fn metric_names(&self) -> &[&'static str] {
        T::METRICS
    }
    fn summed_metrics(&self) -> &[&'static str] {
        T::SUMMED
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let d = self.observation_space.dim();
        for (i, ((copy, rng), obs)) in self
            .copies
            .iter_mut()
            .zip(&mut self.rngs)
            .zip(self.obs.chunks_mut(d))
            .enumerate()
        {
            *rng = ChaCha8Rng::seed_from_u64(copy_seed(seed, i));
            copy.reset(rng, obs);
        }
        self.obs.clone()
    }

    fn step(&mut self, actions: &[f32]) -> Step {
        let n = self.copies.len();
        let d = self.observation_space.dim();
        let mut out = Step {
            reward: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            ..Step::default()
        };
        for (((copy, rng), obs), a) in self
            .copies
            .iter_mut()
            .zip(&mut self.rngs)
            .zip(self.obs.chunks_mut(d))
            .zip(actions.chunks(self.set.dim()))
        {
            let o = copy.step(self.set.item_of(a), rng, obs, &mut out.metrics);
            out.final_obs.extend_from_slice(obs);
            if o.terminated || o.truncated {
                copy.reset(rng, obs);
            }
            out.reward.push(o.reward);
            out.terminated.push(o.terminated);
            out.truncated.push(o.truncated);
        }
        out.obs = self.obs.clone();
        out
    }
}
