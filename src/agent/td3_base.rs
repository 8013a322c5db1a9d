//! The TD3 base every method on it builds: the primary critic with its target (`Primary`),
//! the policy delay (`Delay`), an actor with its target (`TrainedActor`), the plain copies that
//! act (`ActingCache`), the authors' init options and the loss metrics. `td3` is these parts
//! and nothing more.

use super::{AgentContext, Stream, stream};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{InitScheme, TrainConfig};
use crate::metrics::Metric;
use crate::nn::{Actor, Compute, Optim, Orthogonal, TwinCritic, matrix, soft_update};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The authors' initialization's generator, when `init = "orthogonal"`: each network is redrawn
/// right after its default draws, from this stream of its own, so that the default draws of the
/// networks after it stay what they were.
pub(super) fn orthogonal_init(config: &TrainConfig, seed: u64) -> Option<ChaCha8Rng> {
    (config.init == InitScheme::Orthogonal).then(|| stream(seed, Stream::InitOrthogonal))
}

/// `net` redrawn by the authors' initialization when it is on (`rng` is its stream).
pub(super) fn reinit<N: Orthogonal>(net: N, rng: &mut Option<ChaCha8Rng>) -> N {
    match rng {
        Some(rng) => net.orthogonal(rng),
        None => net,
    }
}

/// An actor with the authors' final LayerNorm when `actor_final_norm` is on.
pub(super) fn final_norm(actor: Actor, config: &TrainConfig, device: &Device) -> Actor {
    if config.actor_final_norm {
        actor.with_final_norm(device)
    } else {
        actor
    }
}

/// What every method on the TD3 base holds besides its actors: the primary critic, the delay,
/// TD3's generator (exploration and target smoothing noise), the devices and the dimensions.
pub(super) struct Td3Base {
    pub primary: Primary,
    pub delay: Delay,
    pub rng: ChaCha8Rng,
    pub compute: Compute,
    pub obs_dim: usize,
    pub act_dim: usize,
}

impl Td3Base {
    /// The base around `critic`, which the method drew (its place among the method's own
    /// networks fixes the draws of all of them); `smooth` turns target smoothing on.
    pub fn new(context: &AgentContext, critic: TwinCritic, smooth: bool) -> Self {
        Self {
            primary: Primary::new(critic, context.config, smooth),
            delay: Delay::new(context.config),
            rng: stream(context.seed, Stream::Td3),
            compute: context.compute.clone(),
            obs_dim: context.obs_dim,
            act_dim: context.act_dim,
        }
    }

    /// One TD3 critic step (`Primary::update`) with this base's dimensions, devices and draws.
    pub fn update_critic(
        &mut self,
        batch: &Batch,
        propose: impl FnOnce(&Tensor<2>) -> Vec<Tensor<2>>,
    ) {
        let dims = (self.obs_dim, self.act_dim);
        self.primary
            .update(batch, dims, &self.compute, &mut self.rng, propose);
    }

    /// A row-major batch of observations on the plain (no-autodiff) device.
    pub fn plain_obs(&self, obs: &[f32]) -> Tensor<2> {
        let rows = obs.len() / self.obs_dim;
        matrix(obs.to_vec(), rows, self.obs_dim, &self.compute.plain)
    }

    /// A minibatch's observations on the training device.
    pub fn train_obs(&self, batch: &Batch) -> Tensor<2> {
        matrix(
            batch.obs.clone(),
            batch.size,
            self.obs_dim,
            &self.compute.train,
        )
    }
}

impl Persist for Td3Base {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.primary.persist(snapshot)?;
        snapshot.value(&mut self.rng)?;
        self.delay.persist(snapshot)
    }
}

/// TD3's delay: the actors and every target network move (at Polyak rate `tau`) once every
/// `every` critic updates.
pub(crate) struct Delay {
    pub tau: f64,
    every: usize,
    updates: usize,
}

impl Delay {
    pub fn new(config: &TrainConfig) -> Self {
        Self {
            tau: config.tau,
            every: config.policy_delay,
            updates: 0,
        }
    }

    /// Counts one critic update; true when the delayed updates are due.
    pub fn tick(&mut self) -> bool {
        self.updates += 1;
        self.updates.is_multiple_of(self.every)
    }
}

impl Persist for Delay {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.updates)
    }
}

/// Plain (no-autodiff) copies of online networks for acting, made again whenever the
/// optimizers that move those networks have stepped since they were made: `version` is the sum
/// of their step counts (`Optim::steps`), so no update can leave a stale copy behind.
pub(super) struct ActingCache<T> {
    copy: Option<(u64, T)>,
}

impl<T> ActingCache<T> {
    pub fn new() -> Self {
        Self { copy: None }
    }

    /// The copies as of `version`, made by `make` when the cached ones are older.
    pub fn get(&mut self, version: u64, make: impl FnOnce() -> T) -> &T {
        if !matches!(&self.copy, Some((made, _)) if *made == version) {
            self.copy = Some((version, make()));
        }
        &self.copy.as_ref().expect("just made").1
    }
}

/// Per row, the proposal with the highest Q1 of `critic`.
pub(super) fn best_by_q1(
    critic: &TwinCritic,
    obs: &Tensor<2>,
    mut proposals: Vec<Tensor<2>>,
) -> Tensor<2> {
    if proposals.len() == 1 {
        return proposals.pop().expect("one proposal");
    }
    let q: Vec<Tensor<2>> = proposals
        .iter()
        .map(|a| critic.q1(obs.clone(), a.clone()))
        .collect();
    let index: Tensor<2, Int> = Tensor::cat(q, 1).argmax(1); // [n, 1]
    let stacked: Tensor<3> = Tensor::stack(proposals, 1); // [n, K, d]
    let [n, _, d] = stacked.dims();
    let index: Tensor<3, Int> = index.reshape([n, 1, 1]).expand([n, 1, d]);
    stacked.gather(1, index).reshape([n, d])
}

/// The primary twin critic with its target and optimizer: TD3's critic half, trained the same
/// way by every SAVO variant.
pub(super) struct Primary {
    pub critic: TwinCritic,
    pub target: TwinCritic,
    opt: Optim,
    gamma: f32,
    policy_noise: f64,
    noise_clip: f64,
    /// Target policy smoothing (off for discrete tasks, whose target action is an item).
    smooth: bool,
    pub last_loss: Option<Tensor<1>>,
}

impl Persist for Primary {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.module(&mut self.critic)?;
        snapshot.module(&mut self.target)?;
        self.opt.persist(snapshot)?;
        snapshot.tensor(&mut self.last_loss)
    }
}

impl Primary {
    pub fn new(critic: TwinCritic, config: &TrainConfig, smooth: bool) -> Self {
        Self {
            target: critic.valid(),
            critic,
            opt: Optim::adam(config.critic_lr, config.grad_clip),
            gamma: config.gamma as f32,
            policy_noise: config.policy_noise,
            noise_clip: config.noise_clip,
            smooth,
            last_loss: None,
        }
    }

    /// One TD3 critic step on `batch`: y = r + gamma (1 - terminated) min(Q1', Q2')(s', a'),
    /// a' = clip(best + clip(N(0, policy_noise), +-noise_clip)), `best` the proposal of
    /// `propose(s')` with the highest target Q1 (the only one when K = 1).
    pub fn update(
        &mut self,
        batch: &Batch,
        (obs_dim, act_dim): (usize, usize),
        compute: &Compute,
        rng: &mut ChaCha8Rng,
        propose: impl FnOnce(&Tensor<2>) -> Vec<Tensor<2>>,
    ) {
        let n = batch.size;
        let plain = &compute.plain;
        let next_obs = matrix(batch.next_obs.clone(), n, obs_dim, plain);
        let mut next_act = best_by_q1(&self.target, &next_obs, propose(&next_obs));
        if self.smooth {
            let (sigma, clip) = (self.policy_noise, self.noise_clip);
            let noise = (0..n * act_dim)
                .map(|_| (sigma * rng.sample::<f64, _>(StandardNormal)).clamp(-clip, clip) as f32)
                .collect();
            next_act = (next_act + matrix(noise, n, act_dim, plain)).clamp(-1.0, 1.0);
        }
        let next_q = self.target.min_q(next_obs, next_act);
        let reward = matrix(batch.rewards.clone(), n, 1, plain);
        let not_done = matrix(batch.terminated.clone(), n, 1, plain)
            .neg()
            .add_scalar(1.0);
        let y = (reward + not_done.mul(next_q).mul_scalar(self.gamma)).autodiff();

        let train = &compute.train;
        let obs = matrix(batch.obs.clone(), n, obs_dim, train);
        let act = matrix(batch.actions.clone(), n, act_dim, train);
        let (q1, q2) = self.critic.forward(obs, act);
        let loss = (q1 - y.clone()).square().mean() + (q2 - y).square().mean();
        self.last_loss = Some(loss.clone().inner());
        self.critic = self.opt.step(self.critic.clone(), loss);
    }

    /// Steps the critic's optimizer has taken.
    pub fn steps(&self) -> u64 {
        self.opt.steps()
    }

    pub fn soft_update(&mut self, tau: f64) {
        self.target = soft_update(self.target.clone(), &self.critic, tau);
    }
}

/// One deterministic actor with its target and optimizer: TD3's actor half, as `wolpertinger`,
/// `td3-sampling`, `savo-joint` and `greedy-td3` train it.
pub(super) struct TrainedActor {
    pub actor: Actor,
    pub target: Actor,
    opt: Optim,
    pub last_loss: Option<Tensor<1>>,
}

impl Persist for TrainedActor {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.module(&mut self.actor)?;
        snapshot.module(&mut self.target)?;
        self.opt.persist(snapshot)?;
        snapshot.tensor(&mut self.last_loss)
    }
}

impl TrainedActor {
    pub fn new(actor: Actor, config: &TrainConfig) -> Self {
        Self {
            target: actor.valid(),
            actor,
            opt: Optim::adam(config.actor_lr, config.grad_clip),
            last_loss: None,
        }
    }

    /// One step down `loss`, then the target's Polyak step towards the new weights.
    pub fn step(&mut self, loss: Tensor<1>, tau: f64) {
        self.last_loss = Some(loss.clone().inner());
        self.actor = self.opt.step(self.actor.clone(), loss);
        self.target = soft_update(self.target.clone(), &self.actor, tau);
    }

    /// Steps the actor's optimizer has taken.
    pub fn steps(&self) -> u64 {
        self.opt.steps()
    }
}

/// The losses that have been computed, read back as numbers.
pub(super) fn losses(named: &[(Metric, &Option<Tensor<1>>)]) -> Vec<(String, f64)> {
    named
        .iter()
        .filter_map(|(metric, t)| {
            t.as_ref()
                .map(|t| metric.value(f64::from(t.clone().into_scalar::<f32>())))
        })
        .collect()
}
