//! The one adapter from a single-copy task to a `VecEnv`, used by every family: N copies, each
//! drawing from its own generator (`streams::env_copy`: seed, copy, and the training or
//! evaluation env's stream), each reset as soon as its episode
//! ends, with the observation that ended it handed back beside the new episode's first.

use super::{ActionSet, BoxSpace, Step, VecEnv};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::streams::{self, EnvStream};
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

/// One copy of a task. `Persist` saves its episode's state; the adapter keeps its generator.
pub trait EnvCopy: Send + Persist {
    fn observation_space(&self) -> BoxSpace;
    fn action_space(&self) -> BoxSpace;
    /// Discrete tasks: the items, which every copy shares.
    fn action_set(&self) -> Option<Arc<ActionSet>> {
        None
    }
    /// Names of the per-step metrics `step` writes, in order.
    fn metric_names(&self) -> &'static [&'static str] {
        &[]
    }
    /// Those of `metric_names` summed over an episode instead of averaged.
    fn summed_metrics(&self) -> &'static [&'static str] {
        &[]
    }
    /// Tasks with invalid regions: whether `action` would be executed if stepped now.
    fn valid_action(&self, _action: &[f32]) -> Option<bool> {
        None
    }
    /// Starts an episode, writing its first observation.
    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]);
    /// Takes `action` (in the action space's own bounds), writing the observation it reached
    /// and `metric_names().len()` metrics.
    fn step(
        &mut self,
        action: &[f32],
        rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome;
}

/// `copies` stepped together as one `VecEnv`.
pub struct Vectorized<T> {
    copies: Vec<T>,
    rngs: Vec<ChaCha8Rng>,
    /// Each copy's current observation, row-major.
    obs: Vec<f32>,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    set: Option<Arc<ActionSet>>,
}

impl<T: EnvCopy> Vectorized<T> {
    /// The copies' spaces and action set are the first one's.
    pub fn new(copies: Vec<T>) -> Self {
        let first = copies.first().expect("at least one copy");
        let observation_space = first.observation_space();
        Self {
            rngs: (0..copies.len())
                .map(|i| ChaCha8Rng::seed_from_u64(i as u64))
                .collect(),
            obs: vec![0.0; copies.len() * observation_space.dim()],
            action_space: first.action_space(),
            set: first.action_set(),
            observation_space,
            copies,
        }
    }

    pub fn copy(&self, index: usize) -> &T {
        &self.copies[index]
    }

    pub fn copy_mut(&mut self, index: usize) -> &mut T {
        &mut self.copies[index]
    }
}

impl<T: EnvCopy> Persist for Vectorized<T> {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.rngs)?;
        snapshot.value(&mut self.obs)?;
        self.copies.persist(snapshot)
    }
}

impl<T: EnvCopy> VecEnv for Vectorized<T> {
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
        self.set.clone()
    }
    /// Discrete tasks take representations as they are: an affine map onto [-1, 1] keeps the
    /// bits of min-max scaled ones but can round arbitrary ones, and a rounded one costs a
    /// search over all items instead of the exact lookup.
    fn env_actions(&self, unit: &[f32], out: &mut [f32]) {
        match self.set {
            Some(_) => out.copy_from_slice(unit),
            None => self.action_space.from_unit(unit, out),
        }
    }
    fn metric_names(&self) -> &[&'static str] {
        self.copies[0].metric_names()
    }
    fn summed_metrics(&self) -> &[&'static str] {
        self.copies[0].summed_metrics()
    }

    fn valid_actions(&self, actions: &[f32]) -> Option<Vec<bool>> {
        let d = self.action_space.dim();
        self.copies
            .iter()
            .zip(actions.chunks_exact(d))
            .map(|(copy, action)| copy.valid_action(action))
            .collect()
    }

    fn reset_on(&mut self, seed: u64, stream: EnvStream) -> Vec<f32> {
        let d = self.observation_space.dim();
        for (i, ((copy, rng), obs)) in self
            .copies
            .iter_mut()
            .zip(&mut self.rngs)
            .zip(self.obs.chunks_mut(d))
            .enumerate()
        {
            *rng = streams::env_copy(seed, i, stream);
            copy.reset(rng, obs);
        }
        self.obs.clone()
    }

    fn step(&mut self, actions: &[f32]) -> Step {
        let n = self.copies.len();
        let (d, ad) = (self.observation_space.dim(), self.action_space.dim());
        let mut out = Step {
            final_obs: Vec::with_capacity(n * d),
            reward: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            ..Step::default()
        };
        for (((copy, rng), obs), action) in self
            .copies
            .iter_mut()
            .zip(&mut self.rngs)
            .zip(self.obs.chunks_mut(d))
            .zip(actions.chunks(ad))
        {
            let o = copy.step(action, rng, obs, &mut out.metrics);
            out.final_obs.extend_from_slice(obs);
            if o.terminated || o.truncated {
                copy.reset(rng, obs);
            }
            out.reward.push(o.reward);
            out.terminated.push(o.terminated);
            // As Gymnasium: an episode that ended in a terminal state was not cut short.
            out.truncated.push(o.truncated && !o.terminated);
        }
        out.obs = self.obs.clone();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// Counts its steps; its episodes last `length` steps and end both terminated and
    /// truncated; its observation is (step, first draw of the episode).
    struct Counter {
        length: u32,
        steps: u32,
        drawn: f32,
    }

    impl Persist for Counter {
        fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
            snapshot.value(&mut self.steps)?;
            snapshot.value(&mut self.drawn)
        }
    }

    impl EnvCopy for Counter {
        fn observation_space(&self) -> BoxSpace {
            BoxSpace::uniform(2, 0.0, 1e6)
        }
        fn action_space(&self) -> BoxSpace {
            BoxSpace::uniform(1, -1.0, 1.0)
        }
        fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
            self.steps = 0;
            self.drawn = rng.random();
            obs.copy_from_slice(&[0.0, self.drawn]);
        }
        fn step(
            &mut self,
            _: &[f32],
            _: &mut ChaCha8Rng,
            obs: &mut [f32],
            _: &mut Vec<f64>,
        ) -> Outcome {
            self.steps += 1;
            obs.copy_from_slice(&[self.steps as f32, self.drawn]);
            let done = self.steps == self.length;
            Outcome {
                reward: 1.0,
                terminated: done,
                truncated: done,
            }
        }
    }

    #[test]
    fn copies_reset_on_their_own_and_hand_back_the_final_observation() {
        let copies = [1, 2].map(|length| Counter {
            length,
            steps: 0,
            drawn: 0.0,
        });
        let mut env = Vectorized::new(copies.into_iter().collect());
        let first = env.reset(9);
        assert_ne!(first[1], first[3], "each copy has a generator of its own");
        let step = env.step(&[0.0, 0.0]);
        assert_eq!(
            step.final_obs[..2],
            [1.0, first[1]],
            "copy 0 ended at step 1"
        );
        assert_eq!(step.obs[0], 0.0, "and started again");
        assert_ne!(step.obs[1], first[1], "from a new draw");
        assert_eq!(step.obs[2..], [1.0, first[3]], "copy 1 goes on");
        assert_eq!(step.terminated, vec![true, false]);
        assert_eq!(
            step.truncated,
            vec![false, false],
            "terminal, so not cut short"
        );
        assert_eq!(env.reset(9), first, "same seed, same start");
    }
}
