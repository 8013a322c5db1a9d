//! SAVO's hyperparameters: the keys it declares (summarizer, conditioning, stored data,
//! the selection's estimate, noise placement, the authors' `add` init, the list encoder's
//! learning rate), their values, and the conditioning they make.

use crate::agent::selection::SelectionParams;
use crate::agent::stored::StoredParams;
use crate::config::{Key, TrainConfig, check, params};
use crate::nn::{Conditioning, SummaryKind};
use serde::{Deserialize, Serialize};

/// SAVO's own keys beyond the TD3 base that other methods read too.
pub(super) const SAVO_KEYS: &[&str] = &[
    "list_len",
    "selection_epsilon",
    "selection_eps_end",
    "selection_eps_decay_steps",
];

params! {
    /// SAVO's summaries of the earlier proposals and how its successive modules read them.
    pub struct SummaryParams {
        summarizer: Summarizer = Summarizer::Deepset, check::type_only,
            "SAVO's summary of the previous actions: `\"deepset\"`, `\"lstm\"` (bidirectional, outputs averaged) or `\"transformer\"` (one self-attention layer, residual, mean over elements); one per module";
        summary_hidden: usize = 64, check::positive_count,
            "SAVO: the width of the summarizer's hidden layers";
        summary_dim: usize = 32, check::positive_count,
            "SAVO: the size of the summary z of the previous actions";
        summary_pool: Pool = Pool::Mean, check::type_only,
            "SAVO: the deep set's pooling, `\"mean\"` or `\"max\"`";
        conditioning: Conditioner = Conditioner::Film, check::type_only,
            "SAVO: how successive modules read the summary, `\"film\"` (h <- h * gamma(z) + beta(z) after each hidden ReLU) or `\"concat\"` (z beside the input)";
        shared_summarizer: bool = false, check::type_only,
            "SAVO: one summarizer read by all successive actors and one by all successive critics, instead of one per module";
        summary_lr: f64 = 0.0, check::non_negative,
            "SAVO: the summarizers' (list encoders') Adam step size, the paper's table's list-encoder lr (5e-4; the authors' `savo` block forces `WOLP_list_enc_lr = 3e-4`, `large_rl/commons/args.py`); 0: each summarizer trains at its modules' rate (`actor_lr` or `critic_lr`)";
    }
}

params! {
    /// Where SAVO's exploration noise enters its chain of proposals.
    pub struct ChainParams {
        noise_placement: NoisePlacement = NoisePlacement::BeforeNext, check::type_only,
            "SAVO: exploration noise on each a_i before the next actor sees it (Algorithm 1 line 10), or `\"after_chain\"`: a noise-free chain, then noise on all K (the authors' code on continuous tasks); the noise draws are the same either way";
    }
}

params! {
    /// The paper's `add` init of SAVO's modules (and its ablations').
    pub struct InitAddParams {
        init_add: bool = false, check::type_only,
            "SAVO: successive modules' weights perturbed by 0.5 N(0, 1) after init (paper table \"add\"); as the authors' `init_layer_add_noise`, the weights of the conditioned networks only: biases and summarizers are left as drawn";
        init_add_scope: AddScope = AddScope::Successive, check::type_only,
            "SAVO: which modules `init_add` perturbs: `\"successive\"` (actors and critics 1..K-1) or `\"all\"`, actor 0 and the discrete surrogate Q_0 too, as the authors' code applies `init_layer_add_noise` to every cell of its actor and critic lists (`large_rl/policy/arch/arddpg.py`)";
    }
}

/// The keys SAVO declares: its summaries, its selection's estimate, its data, its noise
/// placement and its init.
pub(super) const SAVO_DECLARED: &[&[Key]] = &[
    SummaryParams::KEYS,
    SelectionParams::KEYS,
    StoredParams::KEYS,
    ChainParams::KEYS,
    InitAddParams::KEYS,
];

/// What the ablations without summaries (`savo-no-link`, `ensemble`) read beyond the TD3 base:
/// no actor reads the earlier proposals, so `noise_placement` changes nothing for them.
pub(in crate::agent) const ABLATION_KEYS: &[&str] = SAVO_KEYS;
pub(in crate::agent) const ABLATION_DECLARED: &[&[Key]] = &[
    SelectionParams::KEYS,
    StoredParams::KEYS,
    InitAddParams::KEYS,
];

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
    let params = SummaryParams::of(config);
    let kind = match params.summarizer {
        Summarizer::Deepset => SummaryKind::DeepSet,
        Summarizer::Lstm => SummaryKind::Lstm,
        Summarizer::Transformer => SummaryKind::Transformer,
    };
    Conditioning {
        summary: linked.then_some((kind, params.summary_hidden, params.summary_dim)),
        max_pool: params.summary_pool == Pool::Max,
        film: params.conditioning == Conditioner::Film,
        shared: params.shared_summarizer,
    }
}
