//! `ensemble` (SPEC section 1): K actors all maximizing the primary critic; no successive
//! critics, no conditioning. Acting and the primary target still pick the best proposal by Q1.

use super::AgentEntry;
use super::savo::{Savo, Variant};

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "ensemble",
    summary: "K independent actors on the primary critic, the best by Q1 executed",
    docs: "methods/ensemble.md",
    discrete: true,
    authors_init: true,
    keys: super::savo::ABLATION_DECLARED,
    shared_keys: super::savo::ABLATION_KEYS,
    metrics: super::savo::ENSEMBLE_METRICS,
    validate: |_, _| Ok(()),
    make: |context| Box::new(Savo::new(context, Variant::Ensemble)),
};
