//! The catalog: what the registered methods and tasks declare, composed here at the top of the
//! crate (above `agent` and `env`) and handed down, so that the modules below know no registry:
//! every hyperparameter as one [`Schema`], for what parses sweep files, resolves jobs and
//! labels them, and every metric with who writes it, for `savo-sweep metrics` and the book.

use crate::agent::{self, AgentEntry};
use crate::config::Schema;
use crate::env::{self, EnvEntry};
use crate::metrics::{self, Metric, Writers, Writes};

/// The fields and the keys of every method and task registered now (built-in and added).
pub fn schema() -> Schema {
    let methods = agent::entries().into_iter().flat_map(AgentEntry::declared);
    Schema::new(methods.chain(env::registry().flat_map(EnvEntry::declared)))
}

/// Every metric, with who writes it: the built-in ones in the reference's order, then those
/// that methods and tasks added from outside the crate declare. "Written by" lists the
/// entries that declare the metric, each with its condition.
pub fn metrics() -> Vec<(Metric, String)> {
    let methods = agent::entries();
    let writes: Vec<(&str, &[Writes])> = methods
        .iter()
        .flat_map(|m| m.metrics.iter().map(|group| (m.name, *group)))
        .chain(env::registry().map(|e| (e.name, e.metrics)))
        .collect();
    let mut all: Vec<Metric> = metrics::REGISTRY.to_vec();
    for (_, group) in &writes {
        for w in group.iter() {
            if all.iter().all(|m| m.name != w.metric.name) {
                all.push(w.metric);
            }
        }
    }
    all.into_iter()
        .map(|metric| {
            let writers = match metric.writers {
                Writers::EveryJob => "every job".to_string(),
                Writers::Entries => writers_of(&metric, &writes),
            };
            (metric, writers)
        })
        .collect()
}

/// The entries of `writes` that list `metric`, as "`name` (condition)", each once.
fn writers_of(metric: &Metric, writes: &[(&str, &[Writes])]) -> String {
    let mut names: Vec<String> = Vec::new();
    for (entry, group) in writes {
        for w in group.iter().filter(|w| w.metric.name == metric.name) {
            let name = match w.when {
                "" => format!("`{entry}`"),
                when => format!("`{entry}` ({when})"),
            };
            if !names.contains(&name) {
                names.push(name);
            }
        }
    }
    names.join(", ")
}

/// The metric a stored name is (a family's member included), among every declared one.
pub fn metric(stored: &str) -> Option<Metric> {
    metrics()
        .into_iter()
        .map(|(m, _)| m)
        .find(|m| m.matches(stored))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{CLAIMABLE, FIELDS, TrainConfig};

    #[test]
    fn every_key_is_declared_once_with_a_meaning_and_a_default_it_accepts() {
        let schema = schema();
        let declared = agent::entries()
            .into_iter()
            .flat_map(AgentEntry::declared)
            .chain(env::registry().flat_map(EnvEntry::declared));
        for key in declared {
            assert!(
                FIELDS.iter().all(|f| f.name != key.name),
                "{} is a field and a declaration",
                key.name
            );
            // Entries may share a declaration, not a name.
            let first = schema.key(key.name).unwrap();
            assert_eq!(first.meaning, key.meaning, "{} is declared twice", key.name);
            assert_eq!((first.default)(), (key.default)(), "{}", key.name);
        }
        for key in schema.keys() {
            assert!(!key.meaning.is_empty(), "{}", key.name);
            assert_eq!(
                (key.check)(&(key.default)()),
                Ok(()),
                "{}'s default",
                key.name
            );
        }
        let resolved = schema.resolve(&Default::default()).unwrap();
        assert_eq!(resolved.to_map(), schema.default_map());
        assert_eq!(
            resolved.to_map().keys().collect::<Vec<_>>(),
            schema.default_map().keys().collect::<Vec<_>>(),
            "a resolved config lists every key"
        );
        let _: &TrainConfig = &resolved;
    }

    #[test]
    fn methods_claim_only_the_claimable_fields_and_each_is_claimed_by_a_built_in_one() {
        for entry in agent::entries() {
            for key in entry.shared_keys {
                assert!(CLAIMABLE.contains(key), "{} claims {key}", entry.name);
            }
        }
        // So a method registered later changes no other job's key by claiming one.
        for key in CLAIMABLE {
            assert!(
                agent::entries().iter().any(|e| e.shared_keys.contains(key)),
                "no built-in method claims {key}"
            );
        }
        let td3 = agent::lookup("td3").unwrap();
        let claims_init = AgentEntry {
            name: "claims-init",
            keys: &[],
            shared_keys: &["init"],
            ..*td3
        };
        let err = agent::register(claims_init).unwrap_err();
        assert_eq!(err.key(), Some("init"), "{err}");
        assert!(agent::lookup("claims-init").is_err(), "refused, not added");
    }

    #[test]
    fn a_method_refuses_a_bad_value_of_its_own_key_before_it_is_built() {
        let mut config = TrainConfig::default();
        config.declared.insert("summarizer".into(), "rnn".into());
        let err = schema().check(config.clone()).unwrap_err();
        assert_eq!(err.key(), "summarizer", "{err}");
        let config = crate::config::Checked::default()
            .with(|c| c.declared = config.declared)
            .expect("the fields are fine");
        let savo = agent::lookup("savo").unwrap();
        let err = agent::validate(savo, &config, false).unwrap_err();
        assert_eq!(err.key(), Some("summarizer"), "{err}");
        // A method that does not read the key is not concerned with it.
        assert!(agent::validate(agent::lookup("cem").unwrap(), &config, false).is_ok());
    }
}
