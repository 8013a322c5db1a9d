//! TD3 (Fujimoto et al. 2018) is SAVO with K = 1 (SPEC section 1): the same agent, so `td3` and
//! `savo` with `list_len = 1` give the same numbers. Every TD3 detail (twin critics, target
//! smoothing, delayed actor and target updates, Polyak averaging, truncation bootstrapped, Adam
//! with a global gradient-norm clip) is in `savo.rs`, on its K = 1 path.

use super::AgentEntry;
use super::savo::{Savo, Variant};

pub(super) const ENTRY: AgentEntry = AgentEntry {
    name: "td3",
    summary: "TD3: one deterministic actor, twin critics (SAVO with K = 1)",
    discrete: true,
    authors_init: true,
    // On discrete tasks TD3's surrogate critic is fitted where `successive_data` says.
    own_keys: &["successive_data"],
    validate: |config, _| {
        if config.list_len == 1 {
            Ok(())
        } else {
            Err(super::Refusal::of(
                "list_len",
                format!(
                    "td3 is SAVO with K = 1, so list_len must be 1 (got {}); set list_len under [method.savo]",
                    config.list_len
                ),
            ))
        }
    },
    make: |context| Box::new(Savo::new(context, Variant::Savo)),
};
