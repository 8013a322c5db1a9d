//! `savo-no-link` (SPEC section 1): SAVO without summaries. Each successive module sees only the
//! state, and is still trained on the pruned targets.

use super::AgentEntry;
use super::savo::{Savo, Variant};

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "savo-no-link",
    summary: "SAVO ablation: successive modules see only the state (no summary of previous actions)",
    docs: "methods/savo-no-link.md",
    discrete: true,
    authors_init: true,
    keys: super::savo::ABLATION_DECLARED,
    shared_keys: super::savo::ABLATION_KEYS,
    metrics: super::savo::NO_LINK_METRICS,
    validate: |_, _| Ok(()),
    make: |context| Box::new(Savo::new(context, Variant::NoLink)),
};
