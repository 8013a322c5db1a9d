//! SAVO (the paper's Algorithm 1, SPEC section 1): construction, acting and the update here;
//! its keys (`keys.rs`), its networks as trained (`modules.rs`) and the fitting of the successive
//! critics (`fitting.rs`) beside it. The stored layout of each transition (`agent/stored.rs`)
//! and the discrete surrogate Q_0 (`agent/discrete.rs`) it shares with `td3`.
//!
//! K actor-critic modules on a TD3 base. Actor 0 sees s; actor i >= 1 also sees a summary of
//! the previous proposals a_0..a_{i-1} (detached). Q_0 is the primary twin critic, trained by TD3
//! with the target actors' best proposal (by target Q1) as the next action. Successive critics
//! Q_i regress, without bootstrapping, to the pruned target max_{j<=i} Qbar(s, a_j) (Qbar = min of
//! the target twin critics), and on the executed action to max(Qbar(a_taken), max_{j<i} Qbar(a_j)).
//! Actor i ascends its own Q_i. Acting proposes all K actions (noise on each, before the next
//! actor sees it) and executes the one with the highest primary Q1. With K = 1 this is TD3
//! (`td3.rs`'s agent), operation for operation and draw for draw, as a test keeps.
//!
//! Discrete tasks: proposals live in the representation space and are mapped to their nearest
//! items (1-NN) wherever the primary critic scores them, which only ever sees item
//! representations; the target action is the best target proposal's item, without smoothing
//! noise (it would leave the item set). Since the critic is never trained between items,
//! actor 0 ascends a separate surrogate Q_0(s, a) regressed to Qbar(s, 1-NN(a)) (and to
//! Qbar(s, a_taken) on the executed item), the i = 0 case of the successive critics.
//!
//! What the successive critics (and the surrogate) are fitted at (`successive_data`): by default
//! the proposals as made while acting, noise included and before any 1-NN mapping, stored with
//! each transition (Algorithm 1, line 16; the authors' `mu_list_eps`): Q_i sees the stored a_i
//! given the stored a_<i, and its targets score the stored proposals' items. Actors still ascend
//! their Q_i at their current outputs, given the current noise-free a_<i (as the authors' code).

mod fitting;
mod keys;
mod modules;
mod saturation;

pub(super) use keys::{ABLATION_DECLARED, ABLATION_KEYS};

use keys::{
    AddScope, ChainParams, InitAddParams, NoisePlacement, SAVO_DECLARED, SAVO_KEYS, conditioning_of,
};
use modules::{ActingCopies, Actors, Critics, Link, Optims};
use saturation::Saturation;

use super::candidates::items_of_each;
use super::discrete::Discrete;
use super::selection::{ListTrace, Selection, SelectionParams, gather_rows};
use super::stored::StoredLayout;
use super::td3_base::{ActingCache, Td3Base, final_norm, losses, orthogonal_init, reinit};
use super::{
    Acting, Agent, AgentContext, AgentEntry, Exploration, QProbe, Stream, grid_around, stream,
};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::Checked;
use crate::metrics;
use crate::nn::{
    Actor, Conditioning, SuccessiveActor, SuccessiveCritic, Summary, TwinCritic, matrix,
    soft_update, values,
};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The losses SAVO and `savo-no-link` write: with K = 1 they are TD3, and write what it writes.
const LOSS_METRICS: &[metrics::Writes] = &[
    metrics::Writes::always(metrics::CRITIC_LOSS),
    metrics::Writes::always(metrics::ACTOR_LOSS),
    metrics::Writes::when(
        metrics::SUCCESSIVE_CRITIC_LOSS,
        "K > 1, or on discrete tasks",
    ),
];

/// What SAVO's summarizers write where they have an optimizer of their own.
const SUMMARY_METRICS: &[metrics::Writes] = &[
    metrics::Writes::when(
        metrics::SUMMARY_GRAD_NORM_ACTORS,
        "K > 1, with `shared_summarizer` or `summary_lr` > 0",
    ),
    metrics::Writes::when(
        metrics::SUMMARY_GRAD_NORM_CRITICS,
        "K > 1, with `shared_summarizer` or `summary_lr` > 0",
    ),
];

/// What `savo-no-link` writes.
pub(super) const NO_LINK_METRICS: &[&[metrics::Writes]] = &[
    LOSS_METRICS,
    LIST_METRICS,
    Selection::EVAL_METRICS,
    Exploration::METRICS,
    Saturation::METRICS,
];

/// What SAVO writes: `savo-no-link`'s metrics and its summarizers' gradient norms.
const SAVO_METRICS: &[&[metrics::Writes]] = &[
    LOSS_METRICS,
    LIST_METRICS,
    Selection::EVAL_METRICS,
    Exploration::METRICS,
    Saturation::METRICS,
    SUMMARY_METRICS,
];

/// What `ensemble` writes: no successive critics, but the discrete surrogate.
pub(super) const ENSEMBLE_METRICS: &[&[metrics::Writes]] = &[
    &[
        metrics::Writes::always(metrics::CRITIC_LOSS),
        metrics::Writes::always(metrics::ACTOR_LOSS),
        metrics::Writes::when(
            metrics::SUCCESSIVE_CRITIC_LOSS,
            "on discrete tasks: the surrogate Q_0's",
        ),
    ],
    LIST_METRICS,
    Selection::EVAL_METRICS,
    Exploration::METRICS,
    Saturation::METRICS,
];

/// What a list of K > 1 proposals writes: the selection's metrics and actor 0's return alone.
const LIST_METRICS: &[metrics::Writes] = &[
    metrics::Writes::when(metrics::Q_IMPROVEMENT, "K > 1"),
    metrics::Writes::when(metrics::Q_A0, "K > 1"),
    metrics::Writes::when(metrics::Q_EVALUATIONS, "K > 1"),
    metrics::Writes::when(metrics::CHOSEN_SHARE, "K > 1"),
    metrics::Writes::when(metrics::DISTINCT_PROPOSALS, "K > 1"),
    metrics::Writes::when(metrics::RETURN_VARIANT, "K > 1"),
    metrics::Writes::when(metrics::LENGTH_VARIANT, "K > 1"),
];

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "savo",
    summary: "SAVO: K successive actor-critic modules, deep-set summaries, FiLM or concat",
    docs: "methods/savo.md",
    discrete: true,
    authors_init: true,
    keys: SAVO_DECLARED,
    shared_keys: SAVO_KEYS,
    metrics: SAVO_METRICS,
    validate: |_, _| Ok(()),
    make: |context| Box::new(Savo::new(context, Variant::Savo)),
};

/// SAVO and the ablations that share its machinery. Each differs in two rules, named below:
/// whether successive modules read the earlier proposals, and what actors 1..K-1 ascend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Successive modules see a summary of the previous actions.
    Savo,
    /// Successive modules see only the state, still trained on the pruned targets.
    NoLink,
    /// K unlinked actors all ascending the primary critic; no successive critics.
    Ensemble,
}

impl Variant {
    /// Whether actors and critics i >= 1 read a summary of a_0..a_{i-1} (SAVO's link).
    fn links_proposals(self) -> bool {
        self == Self::Savo
    }

    /// Whether actor i >= 1 ascends a successive critic Q_i fitted to the pruned targets
    /// (else what actor 0 ascends, and no Q_i exists).
    fn ascends_successive_critics(self) -> bool {
        self != Self::Ensemble
    }
}

pub struct Savo {
    variant: Variant,
    base: Td3Base,
    discrete: Option<Discrete>,
    actors: Actors,
    actors_target: Actors,
    critics: Critics,
    acting: ActingCache<ActingCopies>,
    /// Actor 0 first, then actors 1..K-1.
    actor_opts: Optims,
    critic_opts: Optims,
    /// One noise process per proposal index.
    exploration: Vec<Exploration>,
    last_actor_loss: Option<Tensor<1>>,
    last_successive_loss: Option<Tensor<1>>,
    selection: Selection,
    saturation: Saturation,
    noise_placement: NoisePlacement,
    /// Set when the successive critics fit the stored proposals: what each transition keeps.
    stored: Option<StoredLayout>,
    /// The last `act` call's rows in that layout, until the trainer takes them.
    extras: Vec<f32>,
    /// Draws of the warm-up rows' proposals.
    warmup: ChaCha8Rng,
}

/// Where a fresh agent's weights come from. They are drawn in one fixed order, which a stored
/// curve depends on: actor 0, the twin critic, the successive actors, the successive critics,
/// the perturbations of `init_add`, the actors' shared summary, the critics', the discrete
/// surrogate Q_0. Each network is redrawn by the authors' initialization when it is on.
struct Draws<'a> {
    config: &'a Checked,
    dims: (usize, usize),
    device: &'a Device,
    init: ChaCha8Rng,
    orthogonal: Option<ChaCha8Rng>,
    /// `init_add_scope = "all"`: actor 0 and Q_0 draw from a stream of their own, so that
    /// the successive modules keep the draws of the default scope.
    add_first: Option<ChaCha8Rng>,
    /// `init_add`: the successive modules are perturbed copies of the first ones.
    init_add: bool,
    seed: u64,
}

impl<'a> Draws<'a> {
    fn new(context: &'a AgentContext) -> Self {
        let (config, seed) = (context.config, context.seed);
        let init_add = InitAddParams::of(config);
        let add_all = init_add.init_add && init_add.init_add_scope == AddScope::All;
        Self {
            config,
            dims: (context.obs_dim, context.act_dim),
            device: &context.compute.train,
            init: stream(seed, Stream::Init),
            orthogonal: orthogonal_init(config, seed),
            add_first: add_all.then(|| stream(seed, Stream::InitAddFirst)),
            init_add: init_add.init_add,
            seed,
        }
    }

    /// Actor 0 (with its LayerNorm when `actor_final_norm`) and the twin critic.
    fn first_modules(&mut self) -> (Actor, TwinCritic) {
        let (config, (obs, act), dev) = (self.config, self.dims, self.device);
        let actor0 = Actor::new(obs, act, &config.actor_hidden, &mut self.init, dev);
        let actor0 = final_norm(reinit(actor0, &mut self.orthogonal), config, dev);
        let critic = TwinCritic::new(obs, act, &config.critic_hidden, &mut self.init, dev);
        (actor0, reinit(critic, &mut self.orthogonal))
    }

    /// Actors 1..K-1.
    fn successive_actors(&mut self, conditioning: Conditioning) -> Vec<SuccessiveActor> {
        let (config, (obs, act), dev) = (self.config, self.dims, self.device);
        (1..config.list_len)
            .map(|_| {
                let hidden = &config.actor_hidden;
                let a = SuccessiveActor::new(obs, act, hidden, conditioning, &mut self.init, dev);
                let a = reinit(a, &mut self.orthogonal);
                if config.actor_final_norm {
                    a.with_final_norm(dev)
                } else {
                    a
                }
            })
            .collect()
    }

    /// `count` successive critics Q_1..
    fn successive_critics(
        &mut self,
        conditioning: Conditioning,
        count: usize,
    ) -> Vec<SuccessiveCritic> {
        let (config, (obs, act), dev) = (self.config, self.dims, self.device);
        (0..count)
            .map(|_| {
                let hidden = &config.critic_hidden;
                let c = SuccessiveCritic::new(obs, act, hidden, conditioning, &mut self.init, dev);
                reinit(c, &mut self.orthogonal)
            })
            .collect()
    }

    /// `init_add`: the successive modules' weights perturbed (from a stream of their own),
    /// and actor 0's too under `init_add_scope = "all"`.
    fn perturbed(
        &mut self,
        actor0: Actor,
        actors: Vec<SuccessiveActor>,
        critics: Vec<SuccessiveCritic>,
    ) -> (Actor, Vec<SuccessiveActor>, Vec<SuccessiveCritic>) {
        let actor0 = match &mut self.add_first {
            Some(noise) => actor0.perturb_weights(0.5, noise),
            None => actor0,
        };
        if !self.init_add {
            return (actor0, actors, critics);
        }
        let mut noise = stream(self.seed, Stream::InitAdd);
        let actors = actors
            .into_iter()
            .map(|a| a.perturb_weights(0.5, &mut noise))
            .collect();
        let critics = critics
            .into_iter()
            .map(|c| c.perturb_weights(0.5, &mut noise))
            .collect();
        (actor0, actors, critics)
    }

    /// A summarizer that the successive modules of one side share (drawn last, so that
    /// per-module runs keep the draws they had before sharing existed).
    fn shared_summary(&mut self, conditioning: Conditioning) -> Option<Summary> {
        let (obs, act) = self.dims;
        (conditioning.shared && self.config.list_len > 1)
            .then(|| conditioning.summarizer(obs, act, &mut self.init, self.device))
            .flatten()
    }

    /// The discrete tasks' surrogate Q_0, which reads no earlier proposals.
    fn surrogate(&mut self) -> SuccessiveCritic {
        let (config, (obs, act), dev) = (self.config, self.dims, self.device);
        let unlinked = conditioning_of(config, false);
        let hidden = &config.critic_hidden;
        let surrogate = SuccessiveCritic::new(obs, act, hidden, unlinked, &mut self.init, dev);
        let surrogate = reinit(surrogate, &mut self.orthogonal);
        match &mut self.add_first {
            Some(noise) => surrogate.perturb_weights(0.5, noise),
            None => surrogate,
        }
    }
}

impl Savo {
    pub fn new(context: AgentContext, variant: Variant) -> Self {
        let config = context.config;
        let k = config.list_len;
        let conditioning = conditioning_of(config, variant.links_proposals());
        let successive_critics = if variant.ascends_successive_critics() {
            k - 1
        } else {
            0
        };
        // The draws' order is what a stored curve depends on: see `Draws`.
        let mut draws = Draws::new(&context);
        let (actor0, critic) = draws.first_modules();
        let successive = draws.successive_actors(conditioning);
        let critics = draws.successive_critics(conditioning, successive_critics);
        let (actor0, successive, critics) = draws.perturbed(actor0, successive, critics);
        let actors = Actors {
            first: actor0,
            successive,
            summary: draws.shared_summary(conditioning),
        };
        let critics = Critics {
            successive: critics,
            summary: (successive_critics > 0)
                .then(|| draws.shared_summary(conditioning))
                .flatten(),
        };
        let discrete = context
            .action_set
            .clone()
            .map(|set| Discrete::new(set, draws.surrogate(), config));
        // The surrogate Q_0 (discrete) and Q_1.. are what the stored proposals feed.
        let fits_proposals = successive_critics > 0 || discrete.is_some();
        let stored = StoredLayout::of(
            config,
            (k, context.act_dim),
            discrete.is_some(),
            fits_proposals,
        );
        let seed = context.seed;
        Self {
            variant,
            noise_placement: ChainParams::of(config).noise_placement,
            stored,
            extras: Vec::new(),
            warmup: stream(seed, Stream::Warmup),
            base: Td3Base::new(&context, critic, discrete.is_none()),
            discrete,
            actors_target: actors.valid(),
            actor_opts: Optims::new(
                &actors.owners(),
                actors.summary.is_some(),
                config.actor_lr,
                config,
            ),
            critic_opts: Optims::new(
                &critics.owners(),
                critics.summary.is_some(),
                config.critic_lr,
                config,
            ),
            acting: ActingCache::new(),
            actors,
            critics,
            exploration: (0..k)
                .map(|_| Exploration::new(config, context.act_dim))
                .collect(),
            last_actor_loss: None,
            last_successive_loss: None,
            selection: Selection::new(
                k,
                SelectionParams::of(config).selection_critic,
                config,
                seed,
            ),
            saturation: Saturation::new(k),
        }
    }

    fn k(&self) -> usize {
        self.actors.successive.len() + 1
    }

    /// Moves with every step of the actors' and the primary critic's optimizers.
    fn acting_version(&self) -> u64 {
        self.actor_opts.steps() + self.base.primary.steps()
    }

    fn acting_copies(&mut self) -> &ActingCopies {
        let version = self.acting_version();
        let (actors, critic) = (&self.actors, &self.base.primary.critic);
        self.acting
            .get(version, || ActingCopies::of(actors, critic))
    }
}

impl Persist for Savo {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.base.persist(snapshot)?;
        snapshot.module(&mut self.actors)?;
        snapshot.module(&mut self.actors_target)?;
        snapshot.module(&mut self.critics)?;
        self.actor_opts.persist(snapshot)?;
        self.critic_opts.persist(snapshot)?;
        self.exploration.persist(snapshot)?;
        snapshot.tensor(&mut self.last_actor_loss)?;
        snapshot.tensor(&mut self.last_successive_loss)?;
        self.selection.persist(snapshot)?;
        self.saturation.persist(snapshot)?;
        snapshot.value(&mut self.extras)?;
        snapshot.value(&mut self.warmup)?;
        self.discrete.persist(snapshot)
    }
}

impl Savo {
    /// Actions for `obs` by the whole list, with actors i >= 1 reading the earlier proposals
    /// as `link` says (`Link::Intact` but in the evaluation's link ablations).
    fn act_linked(&mut self, obs: &[f32], mode: Acting, link: Link) -> Vec<f32> {
        let noise_scale = mode.noise_scale();
        let rows = obs.len() / self.base.obs_dim;
        let (obs_dim, act_dim, k) = (self.base.obs_dim, self.base.act_dim, self.k());
        let plain = self.base.compute.plain.clone();
        let version = self.acting_version();
        let Self {
            base,
            acting,
            actors,
            exploration,
            discrete,
            saturation,
            ..
        } = self;
        let acting = acting.get(version, || ActingCopies::of(actors, &base.primary.critic));
        let rng = &mut base.rng;
        let obs = matrix(obs.to_vec(), rows, obs_dim, &plain);
        // Successive proposals, each perturbed before the next actor sees it, or (`after_chain`)
        // a noise-free chain perturbed at the end; the draws are the same either way.
        let after_chain = self.noise_placement == NoisePlacement::AfterChain;
        let mut proposals: Vec<Vec<f32>> = Vec::with_capacity(k);
        let mut previous: Vec<Tensor<2>> = Vec::with_capacity(k);
        for (i, noise) in exploration.iter_mut().enumerate() {
            let a = if i == 0 {
                acting.actors.first.forward(obs.clone())
            } else {
                acting.actors.nth_linked(i, obs.clone(), &previous, link)
            };
            let mut a = values(a);
            if mode.exploring() {
                saturation.count(i, &a);
            }
            if !after_chain {
                noise.perturb(&mut a, noise_scale, rng);
            }
            if i + 1 < k {
                previous.push(matrix(a.clone(), rows, act_dim, &plain));
            }
            proposals.push(a);
        }
        if after_chain {
            for (a, noise) in proposals.iter_mut().zip(exploration.iter_mut()) {
                noise.perturb(a, noise_scale, rng);
            }
        }
        let as_proposed = self.stored.map(|_| proposals.clone());
        let items = discrete.as_ref().map(|d| {
            // One search over the items for all K proposals.
            let items = d.set.nearest(&proposals.concat(), 1);
            for (a, items) in proposals.iter_mut().zip(items.chunks(rows)) {
                *a = items.iter().flat_map(|i| d.set.rep(*i).to_vec()).collect();
            }
            items
        });
        let chosen = if k == 1 {
            vec![0; rows]
        } else {
            self.selection
                .choose(&acting.critic, &obs, &proposals, mode.exploring())
        };
        if let (Some(layout), Some(as_proposed)) = (self.stored, as_proposed) {
            self.extras = layout.pack(&as_proposed, items.as_deref(), &chosen);
        }
        if k == 1 {
            return proposals.pop().expect("one proposal");
        }
        gather_rows(&proposals, &chosen)
    }
}

impl Agent for Savo {
    fn take_list_trace(&mut self) -> Option<ListTrace> {
        self.selection.take_trace()
    }

    fn act(&mut self, obs: &[f32], mode: Acting) -> Vec<f32> {
        self.act_linked(obs, mode, Link::Intact)
    }

    fn replay_extras(&self) -> usize {
        self.stored.map_or(0, |layout| layout.width())
    }

    fn take_extras(&mut self) -> Vec<f32> {
        std::mem::take(&mut self.extras)
    }

    /// Warm-up rows were proposed by no actor: their stored lists hold the random action
    /// actually taken at a uniformly random index and K - 1 further uniformly random actions
    /// (random items on discrete tasks), as the authors' random branch does.
    fn warmup_extras(&mut self, actions: &[f32]) -> Vec<f32> {
        let Some(layout) = self.stored else {
            return Vec::new();
        };
        let (k, d) = (layout.k, layout.d);
        let rows = actions.len() / d;
        let set = self.discrete.as_ref().map(|d| d.set.clone());
        let rng = &mut self.warmup;
        let chosen: Vec<usize> = (0..rows).map(|_| rng.random_range(0..k)).collect();
        let mut proposals = vec![Vec::with_capacity(rows * d); k];
        let mut items = vec![0usize; k * rows];
        for (r, executed) in chosen.iter().enumerate() {
            let taken = &actions[r * d..(r + 1) * d];
            for (i, proposal) in proposals.iter_mut().enumerate() {
                let item = match &set {
                    Some(set) if i == *executed => set.item_of(taken),
                    Some(set) => rng.random_range(0..set.len()),
                    None => 0,
                };
                items[i * rows + r] = item;
                match &set {
                    _ if i == *executed => proposal.extend_from_slice(taken),
                    Some(set) => proposal.extend_from_slice(set.rep(item)),
                    None => proposal.extend((0..d).map(|_| rng.random_range(-1.0f32..=1.0))),
                }
            }
        }
        layout.pack(&proposals, set.is_some().then_some(&items[..]), &chosen)
    }

    fn observe(&mut self, done: &[bool]) {
        for e in &mut self.exploration {
            e.reset(done);
        }
    }

    fn update(&mut self, batch: &Batch) {
        let targets = &self.actors_target;
        let set = self.discrete.as_ref().map(|d| d.set.clone());
        self.base.update_critic(batch, |next_obs| {
            items_of_each(set.as_deref(), targets.propose(next_obs))
        });
        let obs = self.base.train_obs(batch);
        let current = if self.critics.successive.is_empty() && self.discrete.is_none() {
            None
        } else {
            self.update_successive_critics(batch)
        };

        if self.base.delay.tick() {
            // No-grad critics pass gradients to the actions only, not to their own weights.
            // What actor 0 ascends: the primary Q1, or (discrete) the surrogate Q_0.
            let frozen = self.base.primary.critic.clone().no_grad();
            let surrogate = self
                .discrete
                .as_ref()
                .map(|d| d.surrogate.clone().no_grad());
            let q0 = |a: Tensor<2>| match &surrogate {
                Some(q) => q.forward(obs.clone(), &[], a, None),
                None => frozen.q1(obs.clone(), a),
            };
            let critics = self.critics.clone().no_grad();
            let first = self.actors.first.forward(obs.clone());
            // Actor i ascends Q_i given the current noise-free a_<i (detached): those that
            // trained the successive critics, or else this chain's own outputs as it goes.
            let chained = current.is_none() && !critics.successive.is_empty();
            let mut previous: Vec<Tensor<2>> = current
                .unwrap_or_default()
                .into_iter()
                .map(|a| a.autodiff())
                .collect();
            if chained {
                previous.push(first.clone().detach());
            }
            let mut actor_loss = q0(first).mean().neg();
            for i in 1..self.k() {
                let q = if !self.variant.ascends_successive_critics() {
                    // Ensemble: unlinked actors, each ascending what actor 0 ascends.
                    q0(self.actors.nth(i, obs.clone(), &[]))
                } else {
                    let a = self.actors.nth(i, obs.clone(), &previous[..i]);
                    if chained && i + 1 < self.k() {
                        previous.push(a.clone().detach());
                    }
                    critics.q(i, obs.clone(), &previous[..i], a)
                };
                actor_loss = actor_loss - q.mean();
            }
            self.last_actor_loss = Some(actor_loss.clone().inner());
            let mut grads = actor_loss.backward();
            let opts = &mut self.actor_opts;
            opts.apply(0, &mut self.actors.first, &mut grads);
            for (i, actor) in self.actors.successive.iter_mut().enumerate() {
                opts.apply(i + 1, actor, &mut grads);
            }
            opts.apply_summary(&mut self.actors.summary, &mut grads);
            self.actors_target = soft_update(
                self.actors_target.clone(),
                &self.actors,
                self.base.delay.tau,
            );
            self.base.primary.soft_update(self.base.delay.tau);
        }
    }

    fn diagnostics(&mut self) -> Vec<(String, f64)> {
        let mut out = losses(&[
            (metrics::CRITIC_LOSS, &self.base.primary.last_loss),
            (metrics::ACTOR_LOSS, &self.last_actor_loss),
            (metrics::SUCCESSIVE_CRITIC_LOSS, &self.last_successive_loss),
        ]);
        for (metric, opts) in [
            (metrics::SUMMARY_GRAD_NORM_ACTORS, &mut self.actor_opts),
            (metrics::SUMMARY_GRAD_NORM_CRITICS, &mut self.critic_opts),
        ] {
            if let Some(norm) = opts.take_summary_norm() {
                out.push(metric.value(norm));
            }
        }
        self.selection.drain(&mut out);
        self.saturation.drain(&mut out);
        Exploration::report(&mut self.exploration, &mut out);
        out
    }

    /// Actor 0 alone (Fig. 4b) and, where the successive actors read the earlier proposals,
    /// the list with that link ablated: a zero summary, or another state's list (issue 37).
    fn eval_variants(&self) -> Vec<&'static str> {
        match (self.k() > 1, self.variant.links_proposals()) {
            (false, _) => Vec::new(),
            (true, false) => vec!["actor0"],
            (true, true) => vec!["actor0", "zeroed_link", "shuffled_link"],
        }
    }

    fn act_variant(&mut self, obs: &[f32], name: &str) -> Vec<f32> {
        let link = match name {
            "zeroed_link" => Some(Link::Zeroed),
            "shuffled_link" => Some(Link::Shuffled),
            "actor0" => None,
            other => panic!("unknown SAVO evaluation variant `{other}`"),
        };
        if let Some(link) = link {
            return self.act_linked(obs, Acting::Greedy, link);
        }
        let rows = obs.len() / self.base.obs_dim;
        let obs = matrix(
            obs.to_vec(),
            rows,
            self.base.obs_dim,
            &self.base.compute.plain.clone(),
        );
        values(self.acting_copies().actors.first.forward(obs))
    }

    fn q_landscape(&mut self, obs: &[f32], grid: usize) -> Vec<QProbe> {
        let plain = self.base.compute.plain.clone();
        let (od, ad) = (self.base.obs_dim, self.base.act_dim);
        let one = matrix(obs.to_vec(), 1, od, &plain);
        let acting = self.acting_copies();
        let proposals: Vec<Vec<f32>> = acting
            .actors
            .propose(&one)
            .into_iter()
            .map(values)
            .collect();
        let (dims, sweep) = grid_around(&proposals[0], grid);
        let points = sweep.len() / ad;
        let repeat = |v: &[f32], width: usize| {
            matrix(
                v.iter().copied().cycle().take(points * width).collect(),
                points,
                width,
                &plain,
            )
        };
        let obs_rows = repeat(obs, od);
        let sweep = matrix(sweep, points, ad, &plain);
        let qbar: Vec<f32> = proposals
            .iter()
            .map(|a| {
                values(
                    self.base
                        .primary
                        .target
                        .min_q(one.clone(), matrix(a.clone(), 1, ad, &plain)),
                )[0]
            })
            .collect();
        let acting = self.acting_copies();
        let mut probes = vec![QProbe {
            critic: "q0".into(),
            grid,
            dims,
            values: values(acting.critic.q1(obs_rows.clone(), sweep.clone())),
            baseline: None,
            proposals: proposals.clone(),
        }];
        let critics = self.critics.valid();
        for i in 1..=critics.successive.len() {
            let previous: Vec<Tensor<2>> = proposals[..i].iter().map(|a| repeat(a, ad)).collect();
            probes.push(QProbe {
                critic: format!("q{i}"),
                grid,
                dims,
                values: values(critics.q(i, obs_rows.clone(), &previous, sweep.clone())),
                baseline: qbar[..i].iter().copied().reduce(f32::max),
                proposals: proposals.clone(),
            });
        }
        probes
    }

    fn param_count(&self) -> usize {
        self.actors.num_params()
            + self.base.primary.critic.num_params()
            + self.critics.num_params()
            + self
                .discrete
                .as_ref()
                .map_or(0, |d| d.surrogate.num_params())
    }
}
