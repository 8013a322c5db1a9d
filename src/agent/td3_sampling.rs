//! TD3+Sampling: Wolpertinger's candidates and selection, with an extra twin critic imitating
//! the best candidate's value training the actor (the machinery is in `wolpertinger.rs`).

use super::AgentEntry;
use super::selection::Selection;
use super::wolpertinger::{Wolpertinger, validate_k};
use crate::metrics;

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "td3-sampling",
    summary: "TD3+Sampling: Wolpertinger whose actor ascends a critic of the best candidate",
    docs: "methods/td3-sampling.md",
    discrete: true,
    authors_init: false,
    keys: &[super::wolpertinger::CandidateParams::KEYS],
    shared_keys: super::wolpertinger::CANDIDATE_KEYS,
    metrics: &[
        &[
            metrics::Writes::always(metrics::CRITIC_LOSS),
            metrics::Writes::always(metrics::ACTOR_LOSS),
            metrics::Writes::always(metrics::IMITATION_CRITIC_LOSS),
        ],
        Selection::METRICS,
        Selection::EVAL_METRICS,
        super::candidates::VARIANT_METRICS,
        super::Exploration::METRICS,
    ],
    validate: validate_k,
    make: |context| Box::new(Wolpertinger::new(context, true)),
};
