//! The catalog: every method and task a program runs, as one value built once (in `main`, or
//! by the program that embeds the library) and handed down. It sits at the top of the crate
//! (above `agent` and `env`), so that the modules below know no registry: every
//! hyperparameter as one [`Schema`], for what parses sweep files, resolves jobs and labels
//! them, which keys a job reads, and every metric with who writes it, for
//! `savo-sweep metrics` and the book.

use crate::agent::{self, Agent, AgentContext, AgentEntry, AgentError};
use crate::config::{self, Checked, FIELDS, Key, Schema, TrainConfig};
use crate::env::{self, EnvEntry, EnvError, VecEnv};
use crate::metrics::{self, Metric, Writers, Writes};
use crate::registry::{Entry, Registry, Taken};
use serde_json::{Map, Value};
use std::sync::Arc;
use thiserror::Error;

/// Why entries make no catalog. Every rule is checked over all the entries at once, so the
/// order in which they were added decides nothing.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CatalogError {
    #[error(transparent)]
    Taken(#[from] Taken),
    #[error("`{name}` names a method and an env: a job's keys are found by these names")]
    MethodAndEnv { name: &'static str },
    #[error("{kind} `{entry}` declares `{key}`, which is a hyperparameter already ({by})")]
    KeyTaken {
        kind: &'static str,
        entry: &'static str,
        key: &'static str,
        /// Who holds the key: "a field of every job" or the other entry.
        by: String,
    },
    #[error(
        "method `{method}` lists `{key}` in its shared_keys, which may name only {}: every other field is read by every job",
        config::CLAIMABLE.join(", ")
    )]
    NotClaimable {
        method: &'static str,
        key: &'static str,
    },
}

impl CatalogError {
    /// The hyperparameter at fault, where one is.
    pub fn key(&self) -> Option<&'static str> {
        match self {
            Self::KeyTaken { key, .. } | Self::NotClaimable { key, .. } => Some(key),
            Self::Taken(_) | Self::MethodAndEnv { .. } => None,
        }
    }
}

/// The methods and tasks of one program, with what they declare composed. Shared (`Arc`):
/// every job resolved against it carries it (`train::JobSpec`).
///
/// ```
/// use savo::catalog::Catalog;
/// let catalog = Catalog::builtin();
/// assert!(catalog.reads_key("savo", "mine", "summary_dim"));
/// assert!(!catalog.reads_key("td3", "mine", "summary_dim"));
/// // A program adds its own entries; one that takes a built-in name is refused.
/// let td3 = *catalog.method("td3").unwrap();
/// let twice = Catalog::builder().method(td3).build().unwrap_err();
/// assert_eq!(twice.to_string(), "method `td3` exists already");
/// ```
pub struct Catalog {
    methods: Registry<AgentEntry>,
    tasks: Registry<EnvEntry>,
    schema: Schema,
    /// Every key's default, in the schema's order.
    defaults: Map<String, Value>,
    metrics: Vec<(Metric, String)>,
}

impl std::fmt::Debug for Catalog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Catalog")
            .field("methods", &self.methods.names())
            .field("tasks", &self.tasks.names())
            .finish_non_exhaustive()
    }
}

/// The entries of a catalog being built: the crate's own, then those a program adds.
pub struct CatalogBuilder {
    methods: Vec<AgentEntry>,
    tasks: Vec<EnvEntry>,
}

impl CatalogBuilder {
    /// Adds a method beside the built-in ones (CONTRIBUTING.md).
    pub fn method(mut self, entry: AgentEntry) -> Self {
        self.methods.push(entry);
        self
    }

    /// Adds a task beside the built-in ones (CONTRIBUTING.md).
    pub fn task(mut self, entry: EnvEntry) -> Self {
        self.tasks.push(entry);
        self
    }

    /// The catalog, or the first rule its entries break: a name taken twice, a key declared
    /// twice with two meanings (or as a field's name), a shared key no method may claim.
    pub fn build(self) -> Result<Arc<Catalog>, CatalogError> {
        let methods = Registry::new(self.methods)?;
        let tasks = Registry::new(self.tasks)?;
        if let Some(name) = methods.names().into_iter().find(|n| tasks.get(n).is_some()) {
            return Err(CatalogError::MethodAndEnv { name });
        }
        for method in &methods {
            if let Some(key) = method
                .shared_keys
                .iter()
                .find(|key| !config::CLAIMABLE.contains(key))
            {
                return Err(CatalogError::NotClaimable {
                    method: method.name,
                    key,
                });
            }
        }
        let declarations = methods
            .iter()
            .map(|m| (AgentEntry::KIND, m.name, m.declared().collect()))
            .chain(
                tasks
                    .iter()
                    .map(|t| (EnvEntry::KIND, t.name, t.declared().collect())),
            )
            .collect::<Vec<(&str, &str, Vec<Key>)>>();
        check_declarations(&declarations)?;
        let schema = Schema::new(methods.declared().chain(tasks.declared()));
        let metrics = metrics_of(&methods, &tasks);
        Ok(Arc::new(Catalog {
            methods,
            tasks,
            defaults: schema.default_map(),
            schema,
            metrics,
        }))
    }
}

/// Every key declared once: none named as a field, and entries that declare one name declare
/// it alike (type, default and meaning: methods may share a declaration, as SAVO's ablations
/// share its summarizer's keys). Checks are functions, which cannot be compared: the schema
/// checks a value by the key's first declaration, and a job's method and task check it again
/// by their own before it runs (`JobSpec::resolve`).
fn check_declarations(
    declarations: &[(&'static str, &'static str, Vec<Key>)],
) -> Result<(), CatalogError> {
    let alike =
        |a: &Key, b: &Key| a.ty == b.ty && a.meaning == b.meaning && (a.default)() == (b.default)();
    for (i, (kind, entry, keys)) in declarations.iter().enumerate() {
        for key in keys {
            let taken = |by: String| CatalogError::KeyTaken {
                kind,
                entry,
                key: key.name,
                by,
            };
            if FIELDS.iter().any(|f| f.name == key.name) {
                return Err(taken("a field of every job".into()));
            }
            let earlier = declarations[..=i]
                .iter()
                .flat_map(|(k, e, keys)| keys.iter().map(move |other| (k, e, other)));
            for (other_kind, other, declared) in earlier {
                if declared.name == key.name && !alike(declared, key) {
                    return Err(taken(format!(
                        "{other_kind} `{other}` declares it otherwise"
                    )));
                }
            }
        }
    }
    Ok(())
}

impl Catalog {
    /// The crate's own methods and tasks.
    pub fn builtin() -> Arc<Self> {
        Self::builder()
            .build()
            .expect("the built-in entries make a catalog (catalog tests)")
    }

    /// A catalog of the built-in entries and those a program adds
    /// (`Catalog::builder().method(M).task(T).build()`).
    pub fn builder() -> CatalogBuilder {
        CatalogBuilder {
            methods: agent::REGISTRY.to_vec(),
            tasks: env::built_in().copied().collect(),
        }
    }

    /// The fields and the keys of every method and task here.
    pub fn schema(&self) -> &Schema {
        &self.schema
    }

    /// Every key's default, in the schema's order.
    pub fn defaults(&self) -> &Map<String, Value> {
        &self.defaults
    }

    /// Position of `method` among the methods (unknown names last): the order of figures'
    /// legends and of the looks.
    pub fn method_rank(&self, method: &str) -> usize {
        self.methods
            .iter()
            .position(|m| m.name == method)
            .unwrap_or(usize::MAX)
    }

    pub fn methods(&self) -> &Registry<AgentEntry> {
        &self.methods
    }

    pub fn tasks(&self) -> &Registry<EnvEntry> {
        &self.tasks
    }

    pub fn method(&self, name: &str) -> Result<&AgentEntry, AgentError> {
        self.methods.get(name).ok_or_else(|| AgentError::Unknown {
            name: name.to_string(),
            hint: crate::suggest::hint(name, self.methods.names()),
            known: self.methods.names().join(", "),
        })
    }

    pub fn task(&self, name: &str) -> Result<&EnvEntry, EnvError> {
        self.tasks.get(name).ok_or_else(|| EnvError::Unknown {
            name: name.to_string(),
            hint: crate::suggest::hint(name, self.tasks.names()),
            known: self.tasks.names().join(", "),
        })
    }

    /// Checks that `method` runs on this kind of task with `config`.
    pub fn validate(
        &self,
        method: &AgentEntry,
        config: &TrainConfig,
        discrete: bool,
    ) -> Result<(), AgentError> {
        agent::validate(method, config, discrete, &self.methods)
    }

    /// Validates `context.config` for `method` and builds the agent.
    pub fn agent(&self, method: &str, context: AgentContext) -> Result<Box<dyn Agent>, AgentError> {
        agent::make(self.method(method)?, context, &self.methods)
    }

    /// Builds `num_envs` copies of the task `name` configured by `config`.
    pub fn env(
        &self,
        name: &str,
        config: &Checked,
        num_envs: usize,
    ) -> Result<Box<dyn VecEnv>, EnvError> {
        self.task(name)?.build(config, num_envs)
    }

    /// Whether a job of `method` on `env` reads `key`: the TD3 base and run keys are read by
    /// every job, a method's or a task's own keys only by it, and the fields of
    /// [`config::CLAIMABLE`] only by the methods that list them in `shared_keys`. Job keys
    /// hash what this says a job reads (`train::JobSpec::canonical_json`).
    pub fn reads_key(&self, method: &str, env: &str, key: &str) -> bool {
        if FIELDS.iter().any(|f| f.name == key) && !config::CLAIMABLE.contains(&key) {
            return true;
        }
        let methods = self.methods.iter().map(|m| (m.name, m.key_names()));
        let tasks = self.tasks.iter().map(|t| (t.name, t.key_names()));
        let owners: Vec<&str> = methods
            .chain(tasks)
            .filter(|(_, keys)| keys.contains(&key))
            .map(|(name, _)| name)
            .collect();
        owners.is_empty() || owners.iter().any(|name| *name == method || *name == env)
    }

    /// Every metric, with who writes it: the built-in ones in the reference's order, then those
    /// that methods and tasks added from outside the crate declare. "Written by" lists the
    /// entries that declare the metric, each with its condition.
    pub fn metrics(&self) -> &[(Metric, String)] {
        &self.metrics
    }

    /// The metric a stored name is (a family's member included), among every declared one.
    pub fn metric(&self, stored: &str) -> Option<Metric> {
        self.metrics
            .iter()
            .map(|(m, _)| *m)
            .find(|m| m.matches(stored))
    }
}

fn metrics_of(methods: &Registry<AgentEntry>, tasks: &Registry<EnvEntry>) -> Vec<(Metric, String)> {
    let writes: Vec<(&str, &[Writes])> = methods
        .iter()
        .flat_map(|m| m.metrics.iter().map(|group| (m.name, *group)))
        .chain(tasks.iter().map(|e| (e.name, e.metrics)))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CLAIMABLE;

    #[test]
    fn every_key_is_declared_once_with_a_meaning_and_a_default_it_accepts() {
        let catalog = Catalog::builtin();
        let schema = catalog.schema();
        let declared = catalog
            .methods()
            .declared()
            .chain(catalog.tasks().declared());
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
        let catalog = Catalog::builtin();
        for entry in catalog.methods() {
            for key in entry.shared_keys {
                assert!(CLAIMABLE.contains(key), "{} claims {key}", entry.name);
            }
        }
        // So a method added later changes no other job's key by claiming one.
        for key in CLAIMABLE {
            assert!(
                catalog
                    .methods()
                    .iter()
                    .any(|e| e.shared_keys.contains(key)),
                "no built-in method claims {key}"
            );
        }
        let td3 = catalog.method("td3").unwrap();
        let claims_init = AgentEntry {
            name: "claims-init",
            keys: &[],
            shared_keys: &["init"],
            ..*td3
        };
        let err = Catalog::builder()
            .method(claims_init)
            .build()
            .err()
            .unwrap();
        assert_eq!(err.key(), Some("init"), "{err}");
    }

    #[test]
    fn clashes_are_refused_whichever_entry_comes_first() {
        let catalog = Catalog::builtin();
        let td3 = *catalog.method("td3").unwrap();
        let pendulum = *catalog.task("pendulum").unwrap();
        // A task and a method that declare one name with two meanings, in both orders.
        let summary_dim = catalog.schema().key("summary_dim").copied().unwrap();
        let same: &'static [Key] = Box::leak(Box::new([summary_dim]));
        let other_meaning: &'static [Key] = Box::leak(Box::new([Key {
            meaning: "something else",
            ..summary_dim
        }]));
        let task = EnvEntry {
            name: "other-task",
            keys: Box::leak(Box::new([other_meaning])),
            ..pendulum
        };
        let err = Catalog::builder().task(task).build().err().unwrap();
        assert_eq!(err.key(), Some("summary_dim"), "{err}");
        assert!(err.to_string().contains("declares it otherwise"), "{err}");
        let method = AgentEntry {
            name: "first",
            keys: Box::leak(Box::new([other_meaning])),
            ..td3
        };
        let second = AgentEntry {
            name: "second",
            keys: Box::leak(Box::new([same])),
            ..td3
        };
        for (a, b) in [(method, second), (second, method)] {
            let err = Catalog::builder()
                .method(a)
                .method(b)
                .build()
                .err()
                .unwrap();
            assert_eq!(err.key(), Some("summary_dim"), "{err}");
        }
        // One declaration shared is no clash; a field's name always is.
        let shares = AgentEntry {
            name: "shares",
            keys: Box::leak(Box::new([same])),
            ..td3
        };
        assert!(Catalog::builder().method(shares).build().is_ok());
        let gamma: &'static [Key] = Box::leak(Box::new([Key {
            name: "gamma",
            ..summary_dim
        }]));
        let field = EnvEntry {
            name: "field",
            keys: Box::leak(Box::new([gamma])),
            ..pendulum
        };
        let err = Catalog::builder().task(field).build().err().unwrap();
        assert!(err.to_string().contains("a field of every job"), "{err}");
        // Names: twice in one kind, or once as a method and once as a task.
        let twice = Catalog::builder().method(td3).build().err().unwrap();
        assert_eq!(twice.to_string(), "method `td3` exists already");
        let both = EnvEntry {
            name: "td3",
            ..pendulum
        };
        let err = Catalog::builder().task(both).build().err().unwrap();
        assert!(
            matches!(err, CatalogError::MethodAndEnv { name: "td3" }),
            "{err}"
        );
    }

    #[test]
    fn unknown_names_get_a_hint_and_the_known_ones() {
        let catalog = Catalog::builtin();
        let err = catalog.task("cartpole").err().unwrap().to_string();
        assert!(
            err.contains("pendulum") && err.contains("landscape"),
            "{err}"
        );
        let err = catalog.method("ensembel").err().unwrap().to_string();
        assert!(err.contains("did you mean `ensemble`?"), "{err}");
    }

    #[test]
    fn a_method_refuses_a_bad_value_of_its_own_key_before_it_is_built() {
        let mut config = TrainConfig::default();
        config.declared.insert("summarizer".into(), "rnn".into());
        let catalog = Catalog::builtin();
        let err = catalog.schema().check(config.clone()).unwrap_err();
        assert_eq!(err.key(), "summarizer", "{err}");
        let config = crate::config::Checked::default()
            .with(|c| c.declared = config.declared)
            .expect("the fields are fine");
        let savo = catalog.method("savo").unwrap();
        let err = catalog.validate(savo, &config, false).unwrap_err();
        assert_eq!(err.key(), Some("summarizer"), "{err}");
        // A method that does not read the key is not concerned with it.
        let cem = catalog.method("cem").unwrap();
        assert!(catalog.validate(cem, &config, false).is_ok());
    }
}
