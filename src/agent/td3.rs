//! TD3 (Fujimoto et al. 2018), the `td3` method, and the TD3 base every other method builds on.
//!
//! The agent (`Td3`) is one deterministic actor and a twin critic. Acting: pi(s) plus
//! exploration noise. Update: the critic regresses to r + gamma (1 - terminated) min(Q1', Q2')
//! at the target actor's smoothed action (`Primary::update`); every `policy_delay` critic
//! updates the actor ascends Q1(s, pi(s)) and both targets move at Polyak rate `tau`.
//! On discrete tasks (SPEC section 1) actions are the nearest item's representation, the target
//! action is the target actor's item (no smoothing), and the actor ascends a surrogate Q_0
//! fitted to the critic at the items (`agent::discrete`).
//!
//! It is SAVO with K = 1 (SPEC section 1): `savo` with `list_len = 1` gives the same numbers
//! draw for draw, which a test keeps. The rest of this file is what the methods on the TD3 base
//! share: the primary critic with its target (`Primary`), the delay (`Delay`), an actor with its
//! target (`TrainedActor`), the plain copies that act (`ActingCache`) and the init options.

use super::candidates::items_of;
use super::discrete::Discrete;
use super::stored::{StoredLayout, StoredParams};
use super::{
    Acting, Agent, AgentContext, AgentEntry, Exploration, QProbe, Refusal, Stream, grid_around,
    stream,
};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{InitScheme, TrainConfig};
use crate::metrics::{self, Metric};
use crate::nn::{
    Actor, Compute, Conditioning, Optim, Orthogonal, SuccessiveCritic, TwinCritic, matrix,
    soft_update, values,
};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::{Device, Int, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "td3",
    summary: "TD3: one deterministic actor, twin critics (SAVO with K = 1)",
    docs: "methods/td3.md",
    discrete: true,
    authors_init: true,
    keys: &[StoredParams::KEYS],
    shared_keys: &[],
    metrics: &[
        &[
            metrics::Writes::always(metrics::CRITIC_LOSS),
            metrics::Writes::always(metrics::ACTOR_LOSS),
            metrics::Writes::when(metrics::SUCCESSIVE_CRITIC_LOSS, "on discrete tasks: the surrogate Q_0's"),
        ],
        Exploration::METRICS,
    ],
    validate: |config, _| {
        if config.list_len == 1 {
            Ok(())
        } else {
            Err(Refusal::of(
                "list_len",
                format!(
                    "td3 is SAVO with K = 1, so list_len must be 1 (got {}); set list_len under [method.savo]",
                    config.list_len
                ),
            ))
        }
    },
    make: |context| Box::new(Td3::new(context)),
};

pub struct Td3 {
    /// The twin critic with its target and optimizer, the delay, the exploration and
    /// smoothing generator.
    base: Td3Base,
    actor: TrainedActor,
    exploration: Exploration,
    /// The plain copy of the actor that acts.
    acting: ActingCache<Actor>,
    discrete: Option<Discrete>,
    /// Discrete tasks with `successive_data = "stored"`: each transition keeps the proposal as
    /// proposed (noise included, before the 1-NN) and its item, where Q_0 is fitted.
    stored: Option<StoredLayout>,
    /// The last `act` call's rows in that layout, until the trainer takes them.
    extras: Vec<f32>,
    last_surrogate_loss: Option<Tensor<1>>,
}

impl Td3 {
    pub fn new(context: AgentContext) -> Self {
        let (config, dev) = (context.config, &context.compute.train);
        let (obs_dim, act_dim) = (context.obs_dim, context.act_dim);
        // Draw order (actor, critic, surrogate) is SAVO's with K = 1.
        let mut init = stream(context.seed, Stream::Init);
        let mut orthogonal = orthogonal_init(config, context.seed);
        let actor = Actor::new(obs_dim, act_dim, &config.actor_hidden, &mut init, dev);
        let actor = final_norm(reinit(actor, &mut orthogonal), config, dev);
        let critic = TwinCritic::new(obs_dim, act_dim, &config.critic_hidden, &mut init, dev);
        let critic = reinit(critic, &mut orthogonal);
        let discrete = context.action_set.clone().map(|set| {
            let hidden = &config.critic_hidden;
            let surrogate =
                SuccessiveCritic::new(obs_dim, act_dim, hidden, Conditioning::NONE, &mut init, dev);
            Discrete::new(set, reinit(surrogate, &mut orthogonal), config)
        });
        let stored = StoredLayout::of(config, (1, act_dim), true, discrete.is_some());
        Self {
            base: Td3Base::new(&context, critic, discrete.is_none()),
            actor: TrainedActor::new(actor, config),
            exploration: Exploration::new(config, act_dim),
            acting: ActingCache::new(),
            discrete,
            stored,
            extras: Vec::new(),
            last_surrogate_loss: None,
        }
    }

    fn acting_actor(&mut self) -> &Actor {
        let actor = &self.actor.actor;
        self.acting.get(self.actor.steps(), || actor.valid())
    }

    /// Discrete tasks: one regression step of Q_0 at the minibatch's proposals (as stored, or
    /// the current actor's) to Qbar at their items, and at the executed items to their Qbar.
    fn fit_surrogate(&mut self, batch: &Batch) {
        let Some(set) = self.discrete.as_ref().map(|d| d.set.clone()) else {
            return;
        };
        let (n, obs_dim, act_dim) = (batch.size, self.base.obs_dim, self.base.act_dim);
        let plain = self.base.compute.plain.clone();
        let obs = matrix(batch.obs.clone(), n, obs_dim, &plain);
        let target = &self.base.primary.target;
        let (proposal, qbar, qbar_taken) = match self.stored {
            Some(layout) => {
                let stored = layout.unpack(&batch.extras, n, Some(&set), &plain);
                let item = stored.items.expect("discrete").swap_remove(0);
                let qbar = target.min_q(obs, item);
                // The executed action is the stored proposal's item.
                (stored.proposals[0].clone(), qbar.clone(), qbar)
            }
            None => {
                let proposal = self.acting_actor().forward(obs.clone());
                let target = &self.base.primary.target;
                let qbar = target.min_q(obs.clone(), items_of(Some(&set), proposal.clone()));
                let taken = matrix(batch.actions.clone(), n, act_dim, &plain);
                (proposal, qbar, target.min_q(obs, taken))
            }
        };
        let train = &self.base.compute.train;
        let obs = matrix(batch.obs.clone(), n, obs_dim, train);
        let taken = matrix(batch.actions.clone(), n, act_dim, train);
        let d = self.discrete.as_mut().expect("discrete");
        let loss = d.loss(obs, [proposal.autodiff(), taken], [qbar, qbar_taken]);
        self.last_surrogate_loss = Some(loss.clone().inner());
        d.step(&mut loss.backward());
    }
}

impl Persist for Td3 {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.base.persist(snapshot)?;
        self.actor.persist(snapshot)?;
        self.exploration.persist(snapshot)?;
        snapshot.value(&mut self.extras)?;
        snapshot.tensor(&mut self.last_surrogate_loss)?;
        self.discrete.persist(snapshot)
    }
}

impl Agent for Td3 {
    fn act(&mut self, obs: &[f32], mode: Acting) -> Vec<f32> {
        let obs = self.base.plain_obs(obs);
        let mut action = values(self.acting_actor().forward(obs));
        let scale = mode.noise_scale();
        self.exploration
            .perturb(&mut action, scale, &mut self.base.rng);
        let Some(d) = &self.discrete else {
            return action;
        };
        let items = d.set.nearest(&action, 1);
        if let Some(layout) = self.stored {
            self.extras = layout.pack(&[action], Some(&items), &vec![0; items.len()]);
        }
        items.iter().flat_map(|i| d.set.rep(*i).to_vec()).collect()
    }

    fn replay_extras(&self) -> usize {
        self.stored.map_or(0, |layout| layout.width())
    }

    fn take_extras(&mut self) -> Vec<f32> {
        std::mem::take(&mut self.extras)
    }

    /// A warm-up row's stored proposal is the random action taken, with its item.
    fn warmup_extras(&mut self, actions: &[f32]) -> Vec<f32> {
        let (Some(layout), Some(d)) = (self.stored, &self.discrete) else {
            return Vec::new();
        };
        let items: Vec<usize> = actions.chunks(layout.d).map(|a| d.set.item_of(a)).collect();
        layout.pack(&[actions.to_vec()], Some(&items), &vec![0; items.len()])
    }

    fn observe(&mut self, done: &[bool]) {
        self.exploration.reset(done);
    }

    fn update(&mut self, batch: &Batch) {
        let target_actor = &self.actor.target;
        let set = self.discrete.as_ref().map(|d| d.set.clone());
        self.base.update_critic(batch, |next_obs| {
            vec![items_of(
                set.as_deref(),
                target_actor.forward(next_obs.clone()),
            )]
        });
        self.fit_surrogate(batch);
        if self.base.delay.tick() {
            // A no-grad critic passes gradients to the action only, not to its own weights.
            let obs = self.base.train_obs(batch);
            let action = self.actor.actor.forward(obs.clone());
            let q = match &self.discrete {
                Some(d) => d
                    .surrogate
                    .clone()
                    .no_grad()
                    .forward(obs, &[], action, None),
                None => self.base.primary.critic.clone().no_grad().q1(obs, action),
            };
            let tau = self.base.delay.tau;
            self.actor.step(q.mean().neg(), tau);
            self.base.primary.soft_update(tau);
        }
    }

    fn diagnostics(&mut self) -> Vec<(String, f64)> {
        let mut out = losses(&[
            (metrics::CRITIC_LOSS, &self.base.primary.last_loss),
            (metrics::ACTOR_LOSS, &self.actor.last_loss),
            // As SAVO's with K = 1, whose one "successive" critic is the surrogate.
            (metrics::SUCCESSIVE_CRITIC_LOSS, &self.last_surrogate_loss),
        ]);
        Exploration::report([&mut self.exploration], &mut out);
        out
    }

    fn q_landscape(&mut self, obs: &[f32], grid: usize) -> Vec<QProbe> {
        let (obs_dim, act_dim) = (self.base.obs_dim, self.base.act_dim);
        let plain = self.base.compute.plain.clone();
        let one = self.base.plain_obs(obs);
        let proposal = values(self.acting_actor().forward(one));
        let (dims, sweep) = grid_around(&proposal, grid);
        let points = sweep.len() / act_dim;
        let obs_rows = obs.iter().copied().cycle().take(points * obs_dim).collect();
        let q = self.base.primary.critic.valid().q1(
            matrix(obs_rows, points, obs_dim, &plain),
            matrix(sweep, points, act_dim, &plain),
        );
        vec![QProbe {
            critic: "q0".into(),
            grid,
            dims,
            values: values(q),
            baseline: None,
            proposals: vec![proposal],
        }]
    }

    fn param_count(&self) -> usize {
        self.actor.actor.num_params()
            + self.base.primary.critic.num_params()
            + self
                .discrete
                .as_ref()
                .map_or(0, |d| d.surrogate.num_params())
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn acting_copies_follow_every_critic_step() {
        // With K = 1 the first update of each delay trains the critic alone; the copy that
        // probes Q0 must see it (SAVO's copy used to wait for the next actor update).
        let config = TrainConfig {
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            batch_size: 4,
            ..TrainConfig::default()
        }
        .check()
        .unwrap();
        for method in ["td3", "savo"] {
            let context = AgentContext {
                config: &config,
                obs_dim: 2,
                act_dim: 1,
                compute: Compute::new(crate::nn::DeviceKind::Flex).unwrap(),
                seed: 0,
                action_set: None,
            };
            let mut agent = crate::agent::make(method, context).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let mut replay = crate::replay::ReplayBuffer::new(16, 2, 1, 0);
            for _ in 0..16 {
                let mut draw = |n: usize| -> Vec<f32> {
                    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
                };
                let (obs, action, next) = (draw(2), draw(1), draw(2));
                replay.push(&obs, &action, 1.0, &next, false, &[]);
            }
            let obs = [0.3, -0.2];
            let before = agent.q_landscape(&obs, 5);
            let batch = replay.sample(4, &mut rng);
            agent.update(&batch);
            let after = agent.q_landscape(&obs, 5);
            assert_eq!(
                before[0].proposals, after[0].proposals,
                "{method}: the actor has not moved"
            );
            assert_ne!(
                before[0].values, after[0].values,
                "{method}: the critic has"
            );
        }
    }
}
