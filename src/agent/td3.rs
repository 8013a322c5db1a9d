//! TD3 (Fujimoto et al. 2018), the `td3` method: the TD3 base (`td3_base`) and nothing else.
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
//! draw for draw, which a test keeps. What the methods on the TD3 base share is in `td3_base`.

use super::candidates::items_of;
use super::discrete::Discrete;
use super::stored::{StoredLayout, StoredParams};
use super::td3_base::{
    ActingCache, Td3Base, TrainedActor, final_norm, losses, orthogonal_init, reinit,
};
use super::{
    Acting, Agent, AgentContext, AgentEntry, Exploration, QProbe, Refusal, Stream, grid_around,
    stream,
};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::metrics;
use crate::nn::{Actor, Conditioning, SuccessiveCritic, TwinCritic, matrix, values};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::Tensor;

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
            metrics::Writes::when(
                metrics::SUCCESSIVE_CRITIC_LOSS,
                "on discrete tasks: the surrogate Q_0's",
            ),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrainConfig;
    use crate::nn::Compute;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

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
        let methods =
            crate::registry::Registry::new(crate::agent::REGISTRY.iter().copied()).unwrap();
        for method in ["td3", "savo"] {
            let context = AgentContext {
                config: &config,
                obs_dim: 2,
                act_dim: 1,
                compute: Compute::new(crate::nn::DeviceKind::Flex).unwrap(),
                seed: 0,
                action_set: None,
            };
            let entry = methods.get(method).unwrap();
            let mut agent = crate::agent::make(entry, context, &methods).unwrap();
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
