//! Greedy Actor-Critic (Neumann et al. 2018) and Greedy-TD3 (SPEC section 1).
//!
//! A Gaussian proposal policy samples N actions per state; the primary critic's Q1 keeps the
//! top rho of them, and the actor moves toward those (the conditional cross-entropy update),
//! while the proposal raises their log-likelihood plus an entropy bonus so that it keeps
//! searching. Greedy-AC's actor is itself Gaussian: it explores by sampling, acts by its mean
//! when evaluated, and its critic bootstraps with an action sampled from it. Greedy-TD3's actor
//! is TD3's: deterministic, explored with TD3's noise, regressed onto the top actions, with a
//! smoothed target actor. Greedy-TD3 runs on discrete tasks (samples and proposals mapped to
//! their nearest items); Greedy-AC does not: the density of a representation is not the
//! probability of the item it maps to, so its likelihood update would not be the algorithm's.

use super::candidates::{items_of, nearest_item_reps};
use super::td3_base::{Td3Base, TrainedActor, losses};
use super::{Acting, Agent, AgentContext, AgentEntry, Exploration, Stream, stream};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{check, params};
use crate::env::ActionSet;
use crate::metrics;
use crate::nn::{Actor, GaussianPolicy, Optim, TwinCritic, matrix, values};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::sync::Arc;

params! {
    /// The keys of both greedy methods: how many samples, how many kept, and the entropy bonus.
    pub struct GreedyParams {
        greedy_samples: usize = 30, check::positive_count,
            "`greedy-ac`, `greedy-td3`: actions sampled from the proposal policy per state (N)";
        greedy_rho: f64 = 0.1, check::fraction,
            "`greedy-ac`, `greedy-td3`: the top fraction of the samples by Q1 both policies move to";
        greedy_entropy: f64 = 0.01, check::non_negative,
            "`greedy-ac`, `greedy-td3`: the proposal policy's entropy bonus";
    }
}

/// What both greedy methods write (Greedy-TD3 explores with TD3's noise besides).
pub(super) const GREEDY_METRICS: &[metrics::Writes] = &[
    metrics::Writes::always(metrics::CRITIC_LOSS),
    metrics::Writes::always(metrics::ACTOR_LOSS),
    metrics::Writes::always(metrics::PROPOSAL_LOSS),
    metrics::Writes::always(metrics::PROPOSAL_Q_GAIN),
    metrics::Writes::always(metrics::PROPOSAL_SAMPLES),
];

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "greedy-ac",
    summary: "Greedy Actor-Critic: Gaussian actor and proposal, both moved to the top rho of N samples",
    docs: "methods/greedy-ac.md",
    discrete: false,
    authors_init: false,
    keys: &[GreedyParams::KEYS],
    shared_keys: &[],
    metrics: &[GREEDY_METRICS],
    validate: |_, _| Ok(()),
    make: |context| Box::new(Greedy::new(context, false)),
};

/// The actor of each variant.
#[allow(clippy::large_enum_variant)] // one per agent; its size does not matter
enum Policy {
    /// Greedy-AC: a Gaussian actor (no target copy), its optimizer and last loss.
    Gaussian {
        actor: GaussianPolicy,
        opt: Optim,
        last_loss: Option<Tensor<1>>,
    },
    /// Greedy-TD3: TD3's actor half and its exploration noise.
    Deterministic {
        trained: TrainedActor,
        exploration: Exploration,
    },
}

impl Policy {
    fn last_loss(&self) -> &Option<Tensor<1>> {
        match self {
            Self::Gaussian { last_loss, .. } => last_loss,
            Self::Deterministic { trained, .. } => &trained.last_loss,
        }
    }
}

pub struct Greedy {
    policy: Policy,
    proposal: GaussianPolicy,
    proposal_opt: Optim,
    base: Td3Base,
    set: Option<Arc<ActionSet>>,
    samples: usize,
    top: usize,
    entropy: f64,
    /// Sampling from the policies.
    sampling: ChaCha8Rng,
    last_proposal_loss: Option<Tensor<1>>,
    /// Mean Q1(best sample) - Q1(actor's action) at the last policy update.
    last_improvement: Option<f64>,
}

impl Greedy {
    pub fn new(context: AgentContext, deterministic: bool) -> Self {
        let (config, seed) = (context.config, context.seed);
        let (obs_dim, act_dim) = (context.obs_dim, context.act_dim);
        let mut init = stream(seed, Stream::Init);
        let dev = &context.compute.train;
        let hidden = &config.actor_hidden;
        let policy = if deterministic {
            let actor = Actor::new(obs_dim, act_dim, hidden, &mut init, dev);
            Policy::Deterministic {
                trained: TrainedActor::new(actor, config),
                exploration: Exploration::new(config, act_dim),
            }
        } else {
            Policy::Gaussian {
                actor: GaussianPolicy::new(obs_dim, act_dim, hidden, &mut init, dev),
                opt: Optim::adam(config.actor_lr, config.grad_clip),
                last_loss: None,
            }
        };
        let critic = TwinCritic::new(obs_dim, act_dim, &config.critic_hidden, &mut init, dev);
        let proposal = GaussianPolicy::new(obs_dim, act_dim, hidden, &mut init, dev);
        let greedy = GreedyParams::of(config);
        let samples = greedy.greedy_samples;
        Self {
            policy,
            proposal,
            proposal_opt: Optim::adam(config.actor_lr, config.grad_clip),
            // Greedy-AC's bootstrap action is already a sample: no smoothing on top.
            base: Td3Base::new(
                &context,
                critic,
                deterministic && context.action_set.is_none(),
            ),
            set: context.action_set,
            samples,
            top: ((greedy.greedy_rho * samples as f64).ceil() as usize).clamp(1, samples),
            entropy: greedy.greedy_entropy,
            sampling: stream(seed, Stream::Sampling),
            last_proposal_loss: None,
            last_improvement: None,
        }
    }

    /// The actor's action at `obs` (plain), sampled with std scaled by `spread` (Greedy-AC) or
    /// perturbed by exploration noise of scale `spread` (Greedy-TD3); nearest items on
    /// discrete tasks.
    fn actor_action(&mut self, obs: Tensor<2>, spread: f64) -> Vec<f32> {
        let mut a = match &mut self.policy {
            Policy::Gaussian { actor, .. } => {
                let (mean, log_std) = actor.valid().forward(obs);
                gaussian_sample(&values(mean), &values(log_std), spread, &mut self.sampling)
            }
            Policy::Deterministic {
                trained,
                exploration,
            } => {
                let mut a = values(trained.actor.valid().forward(obs));
                exploration.perturb(&mut a, spread, &mut self.base.rng);
                a
            }
        };
        if let Some(set) = &self.set {
            a = nearest_item_reps(set, &a);
        }
        a
    }

    /// The top `self.top` of `self.samples` proposal samples per row of `obs` by Q1, as
    /// ([n * top, obs_dim] states, [n * top, act_dim] actions) on the plain device, and the
    /// best sample's Q1 per row.
    fn elites(&mut self, obs: &Tensor<2>) -> (Tensor<2>, Tensor<2>, Vec<f32>) {
        let [n, od] = obs.dims();
        let (m, d, top) = (self.samples, self.base.act_dim, self.top);
        let device = obs.device();
        let repeat = |x: &Tensor<2>, times: usize, width: usize| {
            x.clone()
                .unsqueeze_dim::<3>(1)
                .expand([n, times, width])
                .reshape([n * times, width])
        };
        let (mean, log_std) = self.proposal.valid().forward(obs.clone());
        let mut samples = gaussian_sample(
            &values(repeat(&mean, m, d)),
            &values(repeat(&log_std, m, d)),
            1.0,
            &mut self.sampling,
        );
        if let Some(set) = &self.set {
            samples = nearest_item_reps(set, &samples);
        }
        let q = values(self.base.primary.critic.valid().q1(
            repeat(obs, m, od),
            matrix(samples.clone(), n * m, d, &device),
        ));
        let mut chosen = Vec::with_capacity(n * top * d);
        let mut best = Vec::with_capacity(n);
        for r in 0..n {
            let mut order: Vec<usize> = (0..m).collect();
            order.sort_by(|a, b| q[r * m + b].total_cmp(&q[r * m + a]));
            best.push(q[r * m + order[0]]);
            for i in &order[..top] {
                chosen.extend_from_slice(&samples[(r * m + i) * d..(r * m + i + 1) * d]);
            }
        }
        (
            repeat(obs, top, od),
            matrix(chosen, n * top, d, &device),
            best,
        )
    }
}

/// mean + spread * exp(log_std) * N(0, 1), clipped to [-1, 1], elementwise.
fn gaussian_sample(mean: &[f32], log_std: &[f32], spread: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    mean.iter()
        .zip(log_std)
        .map(|(m, s)| {
            let z: f32 = rng.sample(StandardNormal);
            (m + spread as f32 * s.exp() * z).clamp(-1.0, 1.0)
        })
        .collect()
}

impl Persist for Policy {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        match self {
            Self::Gaussian {
                actor,
                opt,
                last_loss,
            } => {
                snapshot.module(actor)?;
                opt.persist(snapshot)?;
                snapshot.tensor(last_loss)
            }
            Self::Deterministic {
                trained,
                exploration,
            } => {
                trained.persist(snapshot)?;
                exploration.persist(snapshot)
            }
        }
    }
}

impl Persist for Greedy {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.policy.persist(snapshot)?;
        snapshot.module(&mut self.proposal)?;
        self.proposal_opt.persist(snapshot)?;
        self.base.persist(snapshot)?;
        snapshot.value(&mut self.sampling)?;
        snapshot.tensor(&mut self.last_proposal_loss)?;
        snapshot.value(&mut self.last_improvement)
    }
}

impl Agent for Greedy {
    fn act(&mut self, obs: &[f32], acting: Acting) -> Vec<f32> {
        let obs = self.base.plain_obs(obs);
        self.actor_action(obs, acting.noise_scale())
    }

    fn observe(&mut self, done: &[bool]) {
        if let Policy::Deterministic { exploration, .. } = &mut self.policy {
            exploration.reset(done);
        }
    }

    fn update(&mut self, batch: &Batch) {
        let n = batch.size;
        let plain = self.base.compute.plain.clone();
        let next_obs = matrix(batch.next_obs.clone(), n, self.base.obs_dim, &plain);
        let next = match &self.policy {
            Policy::Gaussian { .. } => {
                let a = self.actor_action(next_obs, 1.0);
                matrix(a, n, self.base.act_dim, &plain)
            }
            Policy::Deterministic { trained, .. } => {
                items_of(self.set.as_deref(), trained.target.forward(next_obs))
            }
        };
        self.base.update_critic(batch, |_| vec![next]);
        if !self.base.delay.tick() {
            return;
        }
        let obs_plain = matrix(batch.obs.clone(), n, self.base.obs_dim, &plain);
        let own = self.actor_action(obs_plain.clone(), 0.0);
        let own_q = values(
            self.base
                .primary
                .critic
                .valid()
                .q1(obs_plain.clone(), matrix(own, n, self.base.act_dim, &plain)),
        );
        let (states, chosen, best) = self.elites(&obs_plain);
        self.last_improvement = Some(
            best.iter()
                .zip(&own_q)
                .map(|(b, o)| f64::from(b - o))
                .sum::<f64>()
                / n as f64,
        );
        let (states, chosen) = (states.autodiff(), chosen.autodiff());
        match &mut self.policy {
            Policy::Gaussian {
                actor,
                opt,
                last_loss,
            } => {
                let (mean, log_std) = actor.forward(states.clone());
                let loss = GaussianPolicy::log_prob(mean, log_std, chosen.clone())
                    .mean()
                    .neg();
                *last_loss = Some(loss.clone().inner());
                *actor = opt.step(actor.clone(), loss);
            }
            Policy::Deterministic { trained, .. } => {
                let loss = (trained.actor.forward(states.clone()) - chosen.clone())
                    .square()
                    .sum_dim(1)
                    .mean();
                trained.step(loss, self.base.delay.tau);
            }
        }
        let (mean, log_std) = self.proposal.forward(states);
        let entropy = log_std.clone().sum_dim(1).mean();
        let proposal_loss = GaussianPolicy::log_prob(mean, log_std, chosen).mean().neg()
            - entropy.mul_scalar(self.entropy);
        self.last_proposal_loss = Some(proposal_loss.clone().inner());
        self.proposal = self.proposal_opt.step(self.proposal.clone(), proposal_loss);
        self.base.primary.soft_update(self.base.delay.tau);
    }

    fn diagnostics(&mut self) -> Vec<(String, f64)> {
        let mut out = losses(&[
            (metrics::CRITIC_LOSS, &self.base.primary.last_loss),
            (metrics::ACTOR_LOSS, self.policy.last_loss()),
            (metrics::PROPOSAL_LOSS, &self.last_proposal_loss),
        ]);
        // Not SAVO's `q_improvement` and `q_evaluations` (over acting rows): what the update
        // sees, under names of their own.
        if let Some(improvement) = self.last_improvement {
            out.push(metrics::PROPOSAL_Q_GAIN.value(improvement));
        }
        out.push(metrics::PROPOSAL_SAMPLES.value(self.samples as f64));
        if let Policy::Deterministic { exploration, .. } = &mut self.policy {
            Exploration::report([exploration], &mut out);
        }
        out
    }

    fn param_count(&self) -> usize {
        let actor = match &self.policy {
            Policy::Gaussian { actor, .. } => actor.num_params(),
            Policy::Deterministic { trained, .. } => trained.actor.num_params(),
        };
        actor + self.proposal.num_params() + self.base.primary.critic.num_params()
    }
}
