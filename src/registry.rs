//! A registry of named entries, the one type that holds the methods (`agent::AgentEntry`) and
//! the tasks (`env::EnvEntry`): a value built once (`catalog::Catalog`), never global state.

use crate::config::Key;

/// What a registry holds: a named entry that declares keys of its own.
pub trait Entry {
    /// What an entry is, in messages: "method", "env".
    const KIND: &'static str;

    fn name(&self) -> &'static str;

    /// The declarations of the entry's own keys.
    fn declared(&self) -> impl Iterator<Item = Key> + '_;
}

/// Entries with distinct names, in the order they were given.
#[derive(Clone)]
pub struct Registry<E> {
    entries: Vec<E>,
}

/// Why entries make no registry: a name given twice.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{kind} `{name}` exists already")]
pub struct Taken {
    pub kind: &'static str,
    pub name: String,
}

impl<E: Entry> Registry<E> {
    /// The entries in order, or the first name that one of them repeats.
    pub fn new(entries: impl IntoIterator<Item = E>) -> Result<Self, Taken> {
        let mut registry = Self {
            entries: Vec::new(),
        };
        for entry in entries {
            if registry.get(entry.name()).is_some() {
                return Err(Taken {
                    kind: E::KIND,
                    name: entry.name().to_string(),
                });
            }
            registry.entries.push(entry);
        }
        Ok(registry)
    }

    pub fn get(&self, name: &str) -> Option<&E> {
        self.entries.iter().find(|e| e.name() == name)
    }

    pub fn iter(&self) -> std::slice::Iter<'_, E> {
        self.entries.iter()
    }

    pub fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(E::name).collect()
    }

    /// Every entry's own keys, in entry order (a declaration that entries share, each time).
    pub fn declared(&self) -> impl Iterator<Item = Key> + '_ {
        self.entries.iter().flat_map(E::declared)
    }
}

impl<'a, E> IntoIterator for &'a Registry<E> {
    type Item = &'a E;
    type IntoIter = std::slice::Iter<'a, E>;

    fn into_iter(self) -> Self::IntoIter {
        self.entries.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Named(&'static str);

    impl Entry for Named {
        const KIND: &'static str = "thing";

        fn name(&self) -> &'static str {
            self.0
        }

        fn declared(&self) -> impl Iterator<Item = Key> + '_ {
            std::iter::empty()
        }
    }

    #[test]
    fn a_name_given_twice_is_refused_and_order_is_kept() {
        let registry = Registry::new([Named("b"), Named("a")]).unwrap();
        assert_eq!(registry.names(), ["b", "a"]);
        assert_eq!(registry.get("a").map(|e| e.0), Some("a"));
        assert!(registry.get("c").is_none());
        let err = Registry::new([Named("a"), Named("b"), Named("a")])
            .err()
            .unwrap();
        assert_eq!(err.to_string(), "thing `a` exists already");
    }
}
