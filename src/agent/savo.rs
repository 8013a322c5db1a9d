//! SAVO (the paper's Algorithm 1, SPEC section 1), every detail in this file.
//!
//! K actor-critic modules on a TD3 base. Actor 0 sees s; actor i >= 1 also sees a summary of
//! the previous proposals a_0..a_{i-1} (detached). Q_0 is the primary twin critic, trained by TD3
//! with the target actors' best proposal (by target Q1) as the next action. Successive critics
//! Q_i regress, without bootstrapping, to the pruned target max_{j<=i} Qbar(s, a_j) (Qbar = min of
//! the target twin critics), and on the executed action to max(Qbar(a_taken), max_{j<i} Qbar(a_j)).
//! Actor i ascends its own Q_i. Acting proposes all K actions (noise on each, before the next
//! actor sees it) and executes the one with the highest primary Q1. With K = 1 this is TD3,
//! operation for operation and draw for draw.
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

use super::candidates::items_of_each;
use super::td3::{ActingCache, Selection, Td3Base, gather_rows, losses};
use super::{Acting, Agent, AgentContext, AgentEntry, Exploration, QProbe, Stream, stream};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{InitScheme, Key, TrainConfig, check};
use crate::env::ActionSet;
use crate::metrics;
use crate::nn::{
    Actor, Conditioning, Optim, Orthogonal, SuccessiveActor, SuccessiveCritic, Summary,
    SummaryKind, TwinCritic, matrix, soft_update, values,
};
use crate::replay::Batch;
use burn::module::Module;
use burn::tensor::{Device, Gradients, Int, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::sync::Arc;

/// SAVO's own keys beyond the TD3 base that other methods read too.
const SAVO_KEYS: &[&str] = &[
    "list_len",
    "selection_epsilon",
    "selection_eps_end",
    "selection_eps_decay_steps",
];

/// The keys SAVO declares: its summarizer, conditioning and data.
const SAVO_DECLARED: &[Key] = &[
    SUMMARIZER,
    SUMMARY_HIDDEN,
    SUMMARY_DIM,
    SUMMARY_POOL,
    CONDITIONING,
    SHARED_SUMMARIZER,
    SUCCESSIVE_DATA,
    NOISE_PLACEMENT,
    INIT_ADD,
    INIT_ADD_SCOPE,
    SUMMARY_LR,
];

/// What the ablations without summaries (`savo-no-link`, `ensemble`) read beyond the TD3 base:
/// no actor reads the earlier proposals, so `noise_placement` changes nothing for them.
pub(super) const ABLATION_KEYS: &[&str] = SAVO_KEYS;
pub(super) const ABLATION_DECLARED: &[Key] = &[SUCCESSIVE_DATA, INIT_ADD, INIT_ADD_SCOPE];

const SUMMARIZER: Key = Key {
    name: "summarizer",
    default: || json!("deepset"),
    check: check::parses::<Summarizer>,
    meaning: "SAVO's summary of the previous actions: `\"deepset\"`, `\"lstm\"` (bidirectional, outputs averaged) or `\"transformer\"` (one self-attention layer, residual, mean over elements); one per module",
};

const SUMMARY_HIDDEN: Key = Key {
    name: "summary_hidden",
    default: || json!(64),
    check: check::positive_count,
    meaning: "SAVO: the width of the summarizer's hidden layers",
};

const SUMMARY_DIM: Key = Key {
    name: "summary_dim",
    default: || json!(32),
    check: check::positive_count,
    meaning: "SAVO: the size of the summary z of the previous actions",
};

const SUMMARY_POOL: Key = Key {
    name: "summary_pool",
    default: || json!("mean"),
    check: check::parses::<Pool>,
    meaning: "SAVO: the deep set's pooling, `\"mean\"` or `\"max\"`",
};

const CONDITIONING: Key = Key {
    name: "conditioning",
    default: || json!("film"),
    check: check::parses::<Conditioner>,
    meaning: "SAVO: how successive modules read the summary, `\"film\"` (h <- h * gamma(z) + beta(z) after each hidden ReLU) or `\"concat\"` (z beside the input)",
};

const SHARED_SUMMARIZER: Key = Key {
    name: "shared_summarizer",
    default: || json!(false),
    check: check::parses::<bool>,
    meaning: "SAVO: one summarizer read by all successive actors and one by all successive critics, instead of one per module",
};

/// Also `td3`'s on discrete tasks, where its surrogate critic is fitted where this says.
pub(super) const SUCCESSIVE_DATA: Key = Key {
    name: "successive_data",
    default: || json!("stored"),
    check: check::parses::<SuccessiveData>,
    meaning: "SAVO: what the successive critics Q_i (and the discrete surrogate Q_0) are fitted at: the proposals as made while acting, noise included and before any 1-NN mapping, stored with each transition (Algorithm 1 line 16, the authors' `mu_list_eps`), given the stored a_<i; or `\"current\"`, the current noise-free pi_j(s) recomputed at update time (before release 2)",
};

const NOISE_PLACEMENT: Key = Key {
    name: "noise_placement",
    default: || json!("before_next"),
    check: check::parses::<NoisePlacement>,
    meaning: "SAVO: exploration noise on each a_i before the next actor sees it (Algorithm 1 line 10), or `\"after_chain\"`: a noise-free chain, then noise on all K (the authors' code on continuous tasks); the noise draws are the same either way",
};

const INIT_ADD: Key = Key {
    name: "init_add",
    default: || json!(false),
    check: check::parses::<bool>,
    meaning: "SAVO: successive modules' weights perturbed by 0.5 N(0, 1) after init (paper table \"add\"); as the authors' `init_layer_add_noise`, the weights of the conditioned networks only: biases and summarizers are left as drawn",
};

const INIT_ADD_SCOPE: Key = Key {
    name: "init_add_scope",
    default: || json!("successive"),
    check: check::parses::<AddScope>,
    meaning: "SAVO: which modules `init_add` perturbs: `\"successive\"` (actors and critics 1..K-1) or `\"all\"`, actor 0 and the discrete surrogate Q_0 too, as the authors' code applies `init_layer_add_noise` to every cell of its actor and critic lists (`large_rl/policy/arch/arddpg.py`)",
};

const SUMMARY_LR: Key = Key {
    name: "summary_lr",
    default: || json!(0.0),
    check: check::non_negative,
    meaning: "SAVO: the summarizers' (list encoders') Adam step size, the paper's table's list-encoder lr (5e-4; the authors' `savo` block forces `WOLP_list_enc_lr = 3e-4`, `large_rl/commons/args.py`); 0: each summarizer trains at its modules' rate (`actor_lr` or `critic_lr`)",
};

/// Which of SAVO's modules `init_add` perturbs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AddScope {
    /// Successive actors and critics (i >= 1).
    Successive,
    /// Every actor, the successive critics and the discrete surrogate Q_0 (the authors' code).
    All,
}

/// How a deep set pools its elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pool {
    Mean,
    Max,
}

/// What summarizes the previous actions for SAVO's successive modules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Summarizer {
    /// Per-element MLP, pooled, output MLP.
    Deepset,
    /// Bidirectional LSTM over the sequence of previous actions.
    Lstm,
    /// One self-attention layer over the previous actions.
    Transformer,
}

/// How successive modules are conditioned on the summary of previous actions (the key
/// `conditioning`; `nn::Conditioning` is the whole recipe built from it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Conditioner {
    /// h <- h * gamma(z) + beta(z) after each hidden ReLU.
    Film,
    /// z concatenated to the input.
    Concat,
}

/// What SAVO's successive critics (and the discrete surrogate Q_0) are fitted at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SuccessiveData {
    /// The proposals as made while acting, noise included, stored with each transition
    /// (Algorithm 1, line 16; the authors' code).
    Stored,
    /// The current noise-free proposals pi_j(s), recomputed at update time.
    Current,
}

/// Where SAVO's exploration noise enters the chain of proposals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoisePlacement {
    /// On each a_i before the next actor sees it (Algorithm 1, line 10).
    BeforeNext,
    /// On all K after a noise-free chain (the authors' code on continuous tasks).
    AfterChain,
}

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "savo",
    summary: "SAVO: K successive actor-critic modules, deep-set summaries, FiLM or concat",
    discrete: true,
    authors_init: true,
    keys: SAVO_DECLARED,
    shared_keys: SAVO_KEYS,
    validate: |_, _| Ok(()),
    make: |context| Box::new(Savo::new(context, Variant::Savo)),
};

/// SAVO and the ablations that share its machinery.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Successive modules see a summary of the previous actions.
    Savo,
    /// Successive modules see only the state, still trained on the pruned targets.
    NoLink,
    /// K unlinked actors all ascending the primary critic; no successive critics.
    Ensemble,
}

/// Actor 0, actors 1..K-1 and, with `shared_summarizer`, the one summarizer they all read.
#[derive(Module, Debug)]
struct Actors {
    first: Actor,
    successive: Vec<SuccessiveActor>,
    summary: Option<Summary>,
}

impl Actors {
    /// Per actor 0..K-1, whether it has a summarizer of its own.
    fn owners(&self) -> Vec<bool> {
        let successive = self.successive.iter().map(|a| a.has_own_summary());
        std::iter::once(false).chain(successive).collect()
    }

    /// Actor i >= 1 given the previous proposals a_0..a_{i-1}.
    fn nth(&self, i: usize, obs: Tensor<2>, previous: &[Tensor<2>]) -> Tensor<2> {
        self.successive[i - 1].forward(obs, previous, self.summary.as_ref())
    }

    /// The K successive proposals (noise-free) at `obs`.
    fn propose(&self, obs: &Tensor<2>) -> Vec<Tensor<2>> {
        let mut list = vec![self.first.forward(obs.clone())];
        for i in 1..=self.successive.len() {
            let next = self.nth(i, obs.clone(), &list);
            list.push(next);
        }
        list
    }
}

/// Successive critics Q_1..Q_{K-1} and, with `shared_summarizer`, their one summarizer.
#[derive(Module, Debug)]
struct Critics {
    successive: Vec<SuccessiveCritic>,
    summary: Option<Summary>,
}

impl Critics {
    /// Per successive critic, whether it has a summarizer of its own.
    fn owners(&self) -> Vec<bool> {
        self.successive
            .iter()
            .map(|c| c.has_own_summary())
            .collect()
    }

    /// Q_i(s, a_<i, act), i >= 1.
    fn q(&self, i: usize, obs: Tensor<2>, previous: &[Tensor<2>], act: Tensor<2>) -> Tensor<2> {
        self.successive[i - 1].forward(obs, previous, act, self.summary.as_ref())
    }

    /// Q_i at each of `acts`, summarizing a_<i once.
    fn q_each<const N: usize>(
        &self,
        i: usize,
        obs: Tensor<2>,
        previous: &[Tensor<2>],
        acts: [Tensor<2>; N],
    ) -> [Tensor<2>; N] {
        self.successive[i - 1].forward_each(obs, previous, acts, self.summary.as_ref())
    }
}

/// One optimizer per module (each clips its own gradient norm) and one for a shared summarizer;
/// with `summary_lr`, one per module's own summarizer too (module i's entry, `None` without).
struct Optims {
    modules: Vec<Optim>,
    summary: Option<Optim>,
    own_summaries: Vec<Option<Optim>>,
}

/// A module's own summarizer, which `summary_lr` steps apart from the rest of the module.
trait OwnSummary {
    fn own_summary(&mut self) -> Option<&mut Summary>;
}

impl OwnSummary for Actor {
    fn own_summary(&mut self) -> Option<&mut Summary> {
        None
    }
}

impl OwnSummary for SuccessiveActor {
    fn own_summary(&mut self) -> Option<&mut Summary> {
        self.summary_mut()
    }
}

impl OwnSummary for SuccessiveCritic {
    fn own_summary(&mut self) -> Option<&mut Summary> {
        self.summary_mut()
    }
}

impl Optims {
    /// Steps taken by all of them.
    fn steps(&self) -> u64 {
        self.modules
            .iter()
            .chain(&self.summary)
            .chain(self.own_summaries.iter().flatten())
            .map(Optim::steps)
            .sum()
    }

    /// `owners[i]`: whether module i has a summarizer of its own.
    fn new(owners: &[bool], shared: bool, lr: f64, config: &TrainConfig) -> Self {
        let adam = |lr| Optim::adam(lr, config.grad_clip);
        let summary_lr: f64 = SUMMARY_LR.read(config);
        let (own_lr, apart) = if summary_lr > 0.0 {
            (summary_lr, true)
        } else {
            (lr, false)
        };
        Self {
            modules: owners.iter().map(|_| adam(lr)).collect(),
            summary: shared.then(|| adam(own_lr)),
            own_summaries: owners
                .iter()
                .map(|owns| (*owns && apart).then(|| adam(own_lr)))
                .collect(),
        }
    }

    /// Steps module `i` with its share of `grads`: its own summarizer first when it has an
    /// optimizer of its own (which takes the summarizer's gradients), then the rest.
    fn apply<M: Module + OwnSummary>(&mut self, i: usize, module: &mut M, grads: &mut Gradients) {
        if let (Some(opt), Some(summary)) = (&mut self.own_summaries[i], module.own_summary()) {
            *summary = opt.apply(summary.clone(), grads);
        }
        *module = self.modules[i].apply(module.clone(), grads);
    }

    /// Steps the shared summarizer, if there is one, with its share of `grads`.
    fn apply_summary(&mut self, summary: &mut Option<Summary>, grads: &mut Gradients) {
        if let (Some(summary), Some(opt)) = (summary, &mut self.summary) {
            *summary = opt.apply(summary.clone(), grads);
        }
    }
}

impl Persist for Optims {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        self.modules.persist(snapshot)?;
        self.summary.persist(snapshot)?;
        self.own_summaries.persist(snapshot)
    }
}

/// The plain (no-autodiff) copies used to act: actors and the primary critic that selects.
struct ActingCopies {
    actors: Actors,
    critic: TwinCritic,
}

impl ActingCopies {
    fn of(actors: &Actors, critic: &TwinCritic) -> Self {
        Self {
            actors: actors.valid(),
            critic: critic.valid(),
        }
    }
}

/// Discrete tasks: the items and the surrogate Q_0 that actor 0 (and ensemble actors) ascend.
struct Discrete {
    set: Arc<ActionSet>,
    surrogate: SuccessiveCritic,
    opt: Optim,
}

impl Persist for Discrete {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.module(&mut self.surrogate)?;
        self.opt.persist(snapshot)
    }
}

pub struct Savo {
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
    noise_placement: NoisePlacement,
    /// Set when the successive critics fit the stored proposals: what each transition keeps.
    stored: Option<StoredLayout>,
    /// The last `act` call's rows in that layout, until the trainer takes them.
    extras: Vec<f32>,
    /// Draws of the warm-up rows' proposals.
    warmup: ChaCha8Rng,
}

/// SAVO's replay extras per transition: the K proposals as proposed (K x d; noise included,
/// before any 1-NN mapping), on discrete tasks the index of each one's nearest item (so that
/// updates need no search), and the index of the executed proposal (the executed action is
/// that proposal, or its item: updates take its Qbar from the proposals'). In f32, which holds
/// item indices exactly up to 2^24.
#[derive(Debug, Clone, Copy)]
struct StoredLayout {
    k: usize,
    d: usize,
    discrete: bool,
}

/// Stored proposals of a minibatch, proposal by proposal, each [n, d] (plain device).
struct StoredBatch {
    proposals: Vec<Tensor<2>>,
    /// Discrete tasks: the proposals' items, which the primary critic scores instead.
    items: Option<Vec<Tensor<2>>>,
    /// Per row, the index of the executed proposal [n, 1]: the executed action is that
    /// proposal (its item on discrete tasks), so its Qbar is one of theirs.
    chosen: Tensor<2, Int>,
}

impl StoredLayout {
    fn width(&self) -> usize {
        self.k * self.d + if self.discrete { self.k } else { 0 } + 1
    }

    /// Rows of `proposals` (each row-major over the same rows), their nearest `items`
    /// (proposal-major, discrete tasks only) and the `chosen` proposal of each row.
    fn pack(&self, proposals: &[Vec<f32>], items: Option<&[usize]>, chosen: &[usize]) -> Vec<f32> {
        let (k, d, rows) = (self.k, self.d, chosen.len());
        let mut out = Vec::with_capacity(rows * self.width());
        for (r, executed) in chosen.iter().enumerate() {
            for a in proposals {
                out.extend_from_slice(&a[r * d..(r + 1) * d]);
            }
            if let Some(items) = items {
                out.extend((0..k).map(|i| items[i * rows + r] as f32));
            }
            out.push(*executed as f32);
        }
        out
    }

    fn unpack(
        &self,
        extras: &[f32],
        n: usize,
        set: Option<&ActionSet>,
        plain: &Device,
    ) -> StoredBatch {
        let (k, d, w) = (self.k, self.d, self.width());
        debug_assert_eq!(extras.len(), n * w, "a batch of stored proposals");
        let column = |i: usize| -> Vec<f32> {
            extras
                .chunks(w)
                .flat_map(|row| row[i * d..(i + 1) * d].iter().copied())
                .collect()
        };
        let tensors = |rows: Vec<Vec<f32>>| -> Vec<Tensor<2>> {
            rows.into_iter().map(|a| matrix(a, n, d, plain)).collect()
        };
        let items = set.map(|set| {
            tensors(
                (0..k)
                    .map(|i| {
                        extras
                            .chunks(w)
                            .flat_map(|row| set.rep(row[k * d + i] as usize).iter().copied())
                            .collect()
                    })
                    .collect(),
            )
        });
        let chosen = extras.chunks(w).map(|row| row[w - 1] as i64).collect();
        StoredBatch {
            proposals: tensors((0..k).map(column).collect()),
            items,
            chosen: Tensor::from_data(TensorData::new(chosen, [n, 1]), plain),
        }
    }
}

impl Savo {
    pub fn new(context: AgentContext, variant: Variant) -> Self {
        let AgentContext {
            config,
            obs_dim,
            act_dim,
            seed,
            ..
        } = context;
        let (compute, action_set) = (&context.compute, context.action_set.clone());
        let k = config.list_len;
        let mut init = stream(seed, Stream::Init);
        let dev = &compute.train;
        // `init = "orthogonal"` redraws each network right after its default draws, from a
        // stream of its own, so that the default draws stay what they were.
        let mut orthogonal =
            (config.init == InitScheme::Orthogonal).then(|| stream(seed, Stream::InitOrthogonal));
        let o = &mut orthogonal;
        let actor0 = Actor::new(obs_dim, act_dim, &config.actor_hidden, &mut init, dev);
        let actor0 = final_norm(reinit(actor0, o), config, dev);
        let critic = TwinCritic::new(obs_dim, act_dim, &config.critic_hidden, &mut init, dev);
        let critic = reinit(critic, o);
        let linked = variant == Variant::Savo;
        let conditioning = conditioning_of(config, linked);
        let successive_critics = if variant == Variant::Ensemble {
            0
        } else {
            k - 1
        };
        let actors: Vec<SuccessiveActor> = (1..k)
            .map(|_| {
                let hidden = &config.actor_hidden;
                let a =
                    SuccessiveActor::new(obs_dim, act_dim, hidden, conditioning, &mut init, dev);
                let a = reinit(a, o);
                if config.actor_final_norm {
                    a.with_final_norm(dev)
                } else {
                    a
                }
            })
            .collect();
        let critics: Vec<SuccessiveCritic> = (0..successive_critics)
            .map(|_| {
                let hidden = &config.critic_hidden;
                let c =
                    SuccessiveCritic::new(obs_dim, act_dim, hidden, conditioning, &mut init, dev);
                reinit(c, o)
            })
            .collect();
        let add = INIT_ADD.read::<bool>(config);
        let add_all = add && INIT_ADD_SCOPE.read::<AddScope>(config) == AddScope::All;
        // `init_add_scope = "all"`: actor 0 and Q_0 draw from a stream of their own, so that
        // the successive modules keep the draws of the default scope.
        let mut add_first = add_all.then(|| stream(seed, Stream::InitAddFirst));
        let actor0 = match &mut add_first {
            Some(noise) => actor0.perturb_weights(0.5, noise),
            None => actor0,
        };
        let (actors, critics) = if add {
            let mut noise = stream(seed, Stream::InitAdd);
            let actors = actors
                .into_iter()
                .map(|a| a.perturb_weights(0.5, &mut noise))
                .collect();
            let critics = critics
                .into_iter()
                .map(|c| c.perturb_weights(0.5, &mut noise))
                .collect();
            (actors, critics)
        } else {
            (actors, critics)
        };
        // Drawn last, so that per-module runs keep the draws they had before sharing existed.
        let shared = conditioning.shared && k > 1;
        let mut shared_summary = || {
            shared
                .then(|| conditioning.summarizer(obs_dim, act_dim, &mut init, dev))
                .flatten()
        };
        let actors = Actors {
            first: actor0,
            successive: actors,
            summary: shared_summary(),
        };
        let critics = Critics {
            successive: critics,
            summary: if successive_critics > 0 {
                shared_summary()
            } else {
                None
            },
        };
        let discrete = action_set.map(|set| {
            let unlinked = conditioning_of(config, false);
            let hidden = &config.critic_hidden;
            let surrogate =
                SuccessiveCritic::new(obs_dim, act_dim, hidden, unlinked, &mut init, dev);
            let surrogate = reinit(surrogate, &mut orthogonal);
            Discrete {
                set,
                surrogate: match &mut add_first {
                    Some(noise) => surrogate.perturb_weights(0.5, noise),
                    None => surrogate,
                },
                opt: Optim::adam(config.critic_lr, config.grad_clip),
            }
        });
        // The surrogate Q_0 (discrete) and Q_1.. are what the stored proposals feed.
        let fits_proposals = successive_critics > 0 || discrete.is_some();
        let data: SuccessiveData = SUCCESSIVE_DATA.read(config);
        let stored = (data == SuccessiveData::Stored && fits_proposals).then_some(StoredLayout {
            k,
            d: act_dim,
            discrete: discrete.is_some(),
        });
        Self {
            noise_placement: NOISE_PLACEMENT.read(config),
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
            exploration: (0..k).map(|_| Exploration::new(config, act_dim)).collect(),
            last_actor_loss: None,
            last_successive_loss: None,
            selection: Selection::new(k, config, seed),
        }
    }

    fn k(&self) -> usize {
        self.actors.successive.len() + 1
    }

    /// Trains Q_1..Q_{K-1} (and the discrete surrogate Q_0) on the pruned targets, at the
    /// stored proposals or (`successive_data = "current"`) at the current ones, which it then
    /// returns (detached) for the actors' update.
    fn update_successive_critics(&mut self, batch: &Batch) -> Option<Vec<Tensor<2>>> {
        let n = batch.size;
        let plain = &self.base.compute.plain.clone();
        let obs_plain = matrix(batch.obs.clone(), n, self.base.obs_dim, plain);
        let set = self.discrete.as_ref().map(|d| d.set.clone());
        let (proposals, scored, chosen) = match self.stored {
            Some(layout) => {
                let stored = layout.unpack(&batch.extras, n, set.as_deref(), plain);
                let scored = stored.items.unwrap_or_else(|| stored.proposals.clone());
                (stored.proposals, scored, Some(stored.chosen))
            }
            None => {
                let proposals = self.acting_copies().actors.propose(&obs_plain);
                let scored = items_of_each(set.as_deref(), proposals.clone());
                (proposals, scored, None)
            }
        };
        let current = chosen.is_none();
        let qbar: Vec<Tensor<2>> = scored
            .into_iter()
            .map(|a| self.base.primary.target.min_q(obs_plain.clone(), a))
            .collect();
        let qbar_taken = match chosen {
            Some(chosen) => Tensor::cat(qbar.clone(), 1).gather(1, chosen),
            None => {
                let taken = matrix(batch.actions.clone(), n, self.base.act_dim, plain);
                self.base.primary.target.min_q(obs_plain, taken)
            }
        };

        let train = &self.base.compute.train;
        let obs = matrix(batch.obs.clone(), n, self.base.obs_dim, train);
        let taken = matrix(batch.actions.clone(), n, self.base.act_dim, train);
        let previous: Vec<Tensor<2>> = proposals.iter().map(|a| a.clone().autodiff()).collect();
        let mut best_before = qbar[0].clone();
        let mut total: Option<Tensor<1>> = self.discrete.as_ref().map(|d| {
            let [on_proposal, on_taken] = d.surrogate.forward_each(
                obs.clone(),
                &[],
                [previous[0].clone(), taken.clone()],
                None,
            );
            (on_proposal - qbar[0].clone().autodiff()).square().mean()
                + (on_taken - qbar_taken.clone().autodiff()).square().mean()
        });
        for i in 1..self.critics.successive.len() + 1 {
            let best = best_before.clone().max_pair(qbar[i].clone());
            let taken_target = qbar_taken.clone().max_pair(best_before.clone());
            let prev = &previous[..i];
            let [on_proposal, on_taken] =
                self.critics
                    .q_each(i, obs.clone(), prev, [previous[i].clone(), taken.clone()]);
            let loss = (on_proposal - best.clone().autodiff()).square().mean()
                + (on_taken - taken_target.autodiff()).square().mean();
            // Q_i's loss reaches only Q_i (and a shared summarizer): one backward serves all.
            total = Some(match total {
                Some(t) => t + loss,
                None => loss,
            });
            best_before = best;
        }
        let total = total.expect("successive critics or a surrogate to train");
        self.last_successive_loss = Some(total.clone().inner());
        let mut grads = total.backward();
        if let Some(d) = &mut self.discrete {
            d.surrogate = d.opt.apply(d.surrogate.clone(), &mut grads);
        }
        let opts = &mut self.critic_opts;
        for (i, critic) in self.critics.successive.iter_mut().enumerate() {
            opts.apply(i, critic, &mut grads);
        }
        opts.apply_summary(&mut self.critics.summary, &mut grads);
        current.then_some(proposals)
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

/// `net` redrawn by the authors' initialization when it is on (`rng` is its stream).
fn reinit<N: Orthogonal>(net: N, rng: &mut Option<ChaCha8Rng>) -> N {
    match rng {
        Some(rng) => net.orthogonal(rng),
        None => net,
    }
}

/// Actor 0 with the authors' final LayerNorm when `actor_final_norm` is on.
fn final_norm(actor: Actor, config: &TrainConfig, device: &Device) -> Actor {
    if config.actor_final_norm {
        actor.with_final_norm(device)
    } else {
        actor
    }
}

fn conditioning_of(config: &TrainConfig, linked: bool) -> Conditioning {
    let kind = match SUMMARIZER.read(config) {
        Summarizer::Deepset => SummaryKind::DeepSet,
        Summarizer::Lstm => SummaryKind::Lstm,
        Summarizer::Transformer => SummaryKind::Transformer,
    };
    Conditioning {
        summary: linked.then_some((kind, SUMMARY_HIDDEN.read(config), SUMMARY_DIM.read(config))),
        max_pool: SUMMARY_POOL.read::<Pool>(config) == Pool::Max,
        film: CONDITIONING.read::<Conditioner>(config) == Conditioner::Film,
        shared: SHARED_SUMMARIZER.read(config),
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
        snapshot.value(&mut self.extras)?;
        snapshot.value(&mut self.warmup)?;
        self.discrete.persist(snapshot)
    }
}

impl Agent for Savo {
    fn act(&mut self, obs: &[f32], mode: Acting) -> Vec<f32> {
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
                acting.actors.nth(i, obs.clone(), &previous)
            };
            let mut a = values(a);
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
                let q = if critics.successive.is_empty() {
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
        self.selection.drain(&mut out);
        Exploration::report(&mut self.exploration, &mut out);
        out
    }

    fn eval_variants(&self) -> Vec<&'static str> {
        if self.k() > 1 {
            vec!["actor0"]
        } else {
            Vec::new()
        }
    }

    fn act_variant(&mut self, obs: &[f32], name: &str) -> Vec<f32> {
        assert_eq!(name, "actor0", "unknown SAVO evaluation variant");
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
        let dims = ad.min(2);
        let points = grid.pow(dims as u32);
        let one = matrix(obs.to_vec(), 1, od, &plain);
        let acting = self.acting_copies();
        let proposals: Vec<Vec<f32>> = acting
            .actors
            .propose(&one)
            .into_iter()
            .map(values)
            .collect();
        let repeat = |v: &[f32], width: usize| {
            matrix(
                v.iter().copied().cycle().take(points * width).collect(),
                points,
                width,
                &plain,
            )
        };
        let obs_rows = repeat(obs, od);
        // Grid actions: a_0 with its first `dims` coordinates swept over [-1, 1].
        let axis = |i: usize| -1.0 + 2.0 * i as f32 / (grid - 1).max(1) as f32;
        let mut sweep = Vec::with_capacity(points * ad);
        for p in 0..points {
            let mut a = proposals[0].clone();
            a[0] = axis(p / grid.pow(dims as u32 - 1));
            if dims == 2 {
                a[1] = axis(p % grid);
            }
            sweep.extend(a);
        }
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
