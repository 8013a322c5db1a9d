//! SAVO's hyperparameters: the keys it declares (summarizer, conditioning, stored data,
//! noise placement, the authors' `add` init, the list encoder's learning rate), their values,
//! and the conditioning they make.

use crate::agent::stored::SUCCESSIVE_DATA;
use crate::config::{Key, TrainConfig, check};
use crate::nn::{Conditioning, SummaryKind};
use serde::{Deserialize, Serialize};
use serde_json::json;

/// SAVO's own keys beyond the TD3 base that other methods read too.
pub(super) const SAVO_KEYS: &[&str] = &[
    "list_len",
    "selection_epsilon",
    "selection_eps_end",
    "selection_eps_decay_steps",
];

/// The keys SAVO declares: its summarizer, conditioning and data.
pub(super) const SAVO_DECLARED: &[Key] = &[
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
pub(in crate::agent) const ABLATION_KEYS: &[&str] = SAVO_KEYS;
pub(in crate::agent) const ABLATION_DECLARED: &[Key] = &[SUCCESSIVE_DATA, INIT_ADD, INIT_ADD_SCOPE];

pub(super) const SUMMARIZER: Key = Key {
    name: "summarizer",
    default: || json!("deepset"),
    check: check::parses::<Summarizer>,
    meaning: "SAVO's summary of the previous actions: `\"deepset\"`, `\"lstm\"` (bidirectional, outputs averaged) or `\"transformer\"` (one self-attention layer, residual, mean over elements); one per module",
};

pub(super) const SUMMARY_HIDDEN: Key = Key {
    name: "summary_hidden",
    default: || json!(64),
    check: check::positive_count,
    meaning: "SAVO: the width of the summarizer's hidden layers",
};

pub(super) const SUMMARY_DIM: Key = Key {
    name: "summary_dim",
    default: || json!(32),
    check: check::positive_count,
    meaning: "SAVO: the size of the summary z of the previous actions",
};

pub(super) const SUMMARY_POOL: Key = Key {
    name: "summary_pool",
    default: || json!("mean"),
    check: check::parses::<Pool>,
    meaning: "SAVO: the deep set's pooling, `\"mean\"` or `\"max\"`",
};

pub(super) const CONDITIONING: Key = Key {
    name: "conditioning",
    default: || json!("film"),
    check: check::parses::<Conditioner>,
    meaning: "SAVO: how successive modules read the summary, `\"film\"` (h <- h * gamma(z) + beta(z) after each hidden ReLU) or `\"concat\"` (z beside the input)",
};

pub(super) const SHARED_SUMMARIZER: Key = Key {
    name: "shared_summarizer",
    default: || json!(false),
    check: check::parses::<bool>,
    meaning: "SAVO: one summarizer read by all successive actors and one by all successive critics, instead of one per module",
};

pub(super) const NOISE_PLACEMENT: Key = Key {
    name: "noise_placement",
    default: || json!("before_next"),
    check: check::parses::<NoisePlacement>,
    meaning: "SAVO: exploration noise on each a_i before the next actor sees it (Algorithm 1 line 10), or `\"after_chain\"`: a noise-free chain, then noise on all K (the authors' code on continuous tasks); the noise draws are the same either way",
};

pub(super) const INIT_ADD: Key = Key {
    name: "init_add",
    default: || json!(false),
    check: check::parses::<bool>,
    meaning: "SAVO: successive modules' weights perturbed by 0.5 N(0, 1) after init (paper table \"add\"); as the authors' `init_layer_add_noise`, the weights of the conditioned networks only: biases and summarizers are left as drawn",
};

pub(super) const INIT_ADD_SCOPE: Key = Key {
    name: "init_add_scope",
    default: || json!("successive"),
    check: check::parses::<AddScope>,
    meaning: "SAVO: which modules `init_add` perturbs: `\"successive\"` (actors and critics 1..K-1) or `\"all\"`, actor 0 and the discrete surrogate Q_0 too, as the authors' code applies `init_layer_add_noise` to every cell of its actor and critic lists (`large_rl/policy/arch/arddpg.py`)",
};

pub(super) const SUMMARY_LR: Key = Key {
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

/// Where SAVO's exploration noise enters the chain of proposals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoisePlacement {
    /// On each a_i before the next actor sees it (Algorithm 1, line 10).
    BeforeNext,
    /// On all K after a noise-free chain (the authors' code on continuous tasks).
    AfterChain,
}

pub(super) fn conditioning_of(config: &TrainConfig, linked: bool) -> Conditioning {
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
