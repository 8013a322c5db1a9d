//! Greedy-TD3: Greedy Actor-Critic's selection with TD3's deterministic actor and exploration
//! noise (the machinery is in `greedy.rs`).

use super::AgentEntry;
use super::greedy::Greedy;

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "greedy-td3",
    summary: "Greedy-TD3: a TD3 actor regressed onto the top rho of N proposal samples by Q1",
    docs: "methods/greedy-td3.md",
    discrete: true,
    authors_init: false,
    keys: &[super::greedy::GreedyParams::KEYS],
    shared_keys: &[],
    metrics: &[super::greedy::GREEDY_METRICS, super::Exploration::METRICS],
    validate: |_, _| Ok(()),
    make: |context| Box::new(Greedy::new(context, true)),
};
