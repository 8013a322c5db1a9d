//! Hyperparameters of one training job, with SPEC defaults.
//!
//! Sweep files, `--set key=value` and the database all speak this one flat namespace. The
//! struct's serialized default lists the known keys, their types (a key whose default is a
//! list takes list values) and their defaults: its fields are the run keys, the TD3 base and
//! the keys several methods share; methods and tasks declare their own keys (`Key`) in their
//! files. A `TrainConfig` is unchecked; [`TrainConfig::check`] turns it into a [`Checked`],
//! the only kind the trainer, the agents and the tasks take.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    #[error("unknown hyperparameter `{key}`{hint}; known: {known}")]
    UnknownKey {
        key: String,
        /// A "did you mean" for the closest known key, or empty.
        hint: String,
        known: String,
    },
    #[error("hyperparameter `{key}`: {message}")]
    BadValue { key: String, message: String },
}

impl ConfigError {
    /// The hyperparameter the error is about.
    pub fn key(&self) -> &str {
        match self {
            Self::UnknownKey { key, .. } | Self::BadValue { key, .. } => key,
        }
    }
}

/// Exploration noise process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NoiseKind {
    /// Independent N(0, expl_noise) per step.
    Gaussian,
    /// Ornstein-Uhlenbeck (ou_theta, ou_sigma), as the paper's Algorithm 1.
    Ou,
}

/// What epsilon (the actor-noise schedule's value) scales in the Ornstein-Uhlenbeck process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OuScale {
    /// The process runs unscaled and its output is multiplied by epsilon (before release 4's
    /// option): x += -theta x + sigma N, noise eps x.
    Output,
    /// The whole increment is multiplied by epsilon and the state is the noise, as the authors'
    /// `DDPG_OUNoise.noise(scale)` (`large_rl/policy/arch/ddpg.py`): x += (-theta x + sigma N)
    /// eps, stationary std sigma sqrt(eps / (theta (2 - theta eps))).
    Increment,
}

/// Which definition of Mine World and RecSim a job runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskVariant {
    /// The paper's text (SPEC section 3).
    Paper,
    /// The authors' code (`large_rl/envs/mining/`, `large_rl/envs/recsim/`).
    Authors,
}

/// How network weights are initialized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitScheme {
    /// PyTorch's `nn.Linear` default: U(+-1/sqrt(fan_in)) for weights and biases.
    Pytorch,
    /// The authors' code: orthogonal hidden weights with the ReLU gain, output layers with
    /// gain 0.001, zero biases.
    Orthogonal,
}

/// Declares `TrainConfig`'s fields, each once: its name and type, its default, its check
/// (run after the value parses as the type) and its one-line meaning, which is also the
/// field's doc. `FIELDS` lists them as [`Key`]s, as methods and tasks declare theirs, so that
/// validation, `savo-sweep params` and the reference page read one declaration.
macro_rules! fields {
    ($($name:ident: $ty:ty = $default:expr, $check:expr, $meaning:literal;)*) => {
        /// One job's hyperparameters, unchecked: [`TrainConfig::check`] makes a [`Checked`].
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        // Unknown keys are refused by `check_value`, before anything is deserialized (serde
        // cannot deny them beside a flattened map).
        #[serde(default)]
        pub struct TrainConfig {
            $(#[doc = $meaning] pub $name: $ty,)*
            /// The keys that methods and tasks declare in their own files (`Key`), by name:
            /// read with `Key::read`. A job's canonical JSON orders them by
            /// `CANONICAL_ORDER`, where the keys that were fields before keep their place.
            #[serde(flatten)]
            pub declared: Map<String, Value>,
        }

        impl Default for TrainConfig {
            fn default() -> Self {
                Self {
                    $($name: $default,)*
                    declared: declared_keys()
                        .into_iter()
                        .map(|key| (key.name.to_string(), (key.default)()))
                        .collect(),
                }
            }
        }

        /// The run keys, the TD3 base and the keys several methods share, in field order.
        pub const FIELDS: &[Key] = &[$(Key {
            name: stringify!($name),
            default: || serde_json::to_value::<$ty>($default).expect("a default serializes"),
            check: |value| {
                serde_json::from_value::<$ty>(value.clone()).map_err(|e| e.to_string())?;
                ($check)(value)
            },
            meaning: $meaning,
        }),*];
    };
}

fields! {
    total_steps: u64 = 100_000, check::positive_count,
        "env transitions to train for (summed over copies)";
    eval_every: u64 = 5_000, check::positive_count,
        "evaluate every this many transitions, at step 0 (untrained) and at the end";
    eval_episodes: usize = 10, check::positive_count,
        "noise-free evaluation episodes, on an env seeded seed + 100 (on a stream of its own)";
    num_envs: usize = 1, check::positive_count, "copies of the env stepped together";
    warmup_steps: u64 = 10_000, check::count, "uniformly random actions before learning starts";
    update_every: u64 = 1, check::positive_count,
        "after warm-up, a phase of `updates_per_phase` gradient updates runs every `update_every` transitions (summed over copies): 1 and 1 is one update per transition; the paper's epochs are 2000 and 20 (Mine World), 1250 and 50 (MuJoCo), 1000 and 20 (RecSim)";
    updates_per_phase: usize = 1, check::positive_count,
        "gradient updates per phase (see `update_every`); `updates_per_step` of earlier releases is `updates_per_phase` at `update_every = 1`";
    batch_size: usize = 256, check::positive_count, "transitions per gradient update";
    buffer_size: usize = 1_000_000, check::positive_count,
        "replay capacity in transitions, at least `batch_size`; the oldest are overwritten";
    gamma: f64 = 0.99, check::unit, "discount";
    tau: f64 = 0.005, check::fraction, "Polyak averaging rate of the target networks";
    actor_lr: f64 = 3e-4, check::positive, "the actors' Adam step size (epsilon 1e-8)";
    critic_lr: f64 = 3e-4, check::positive, "the critics' Adam step size (epsilon 1e-8)";
    policy_delay: usize = 2, check::positive_count,
        "TD3: actor and target updates every this many critic updates";
    policy_noise: f64 = 0.2, check::non_negative,
        "TD3's target policy smoothing: noise std, as a fraction of the action range";
    noise_clip: f64 = 0.5, check::non_negative,
        "TD3's target policy smoothing: the noise is clipped to +-this";
    noise: NoiseKind = NoiseKind::Gaussian, type_only,
        "exploration noise: `\"gaussian\"` (std `expl_noise`) or `\"ou\"` (Ornstein-Uhlenbeck, `ou_theta` and `ou_sigma`, as the paper's Algorithm 1)";
    expl_noise: f64 = 0.1, check::non_negative,
        "Gaussian exploration std, as a fraction of the action range";
    ou_theta: f64 = 0.15, check::non_negative, "Ornstein-Uhlenbeck exploration: mean reversion";
    ou_sigma: f64 = 0.2, check::non_negative, "Ornstein-Uhlenbeck exploration: std";
    ou_scale: OuScale = OuScale::Output, type_only,
        "what epsilon scales in the OU process: `\"output\"` (an unscaled process times epsilon) or `\"increment\"` (the whole increment times epsilon, as the authors' `DDPG_OUNoise`, `large_rl/policy/arch/ddpg.py`: its spread stays sigma sqrt(eps / (theta (2 - theta eps))), 0.037 at eps 0.01)";
    eps_start: f64 = 1.0, check::unit,
        "the exploration noise is scaled by epsilon, decaying linearly from `eps_start` to `eps_end` over `eps_decay_steps` transitions after warm-up";
    eps_end: f64 = 1.0, check::unit,
        "the noise scale after its decay (equal to `eps_start` when `eps_decay_steps` is 0)";
    eps_decay_steps: u64 = 0, check::count,
        "transitions the noise scale decays over (0: constant `eps_start`)";
    grad_clip: f64 = 1.0, check::non_negative, "global gradient-norm clip, 0 disables";
    flush_denormals: bool = false, flush_denormals_check,
        "flush subnormal floats to zero on the job's thread (x86-64 FTZ/DAZ): about 25% faster training where Adam's second moments get tiny, other curves";
    actor_hidden: Vec<usize> = vec![256, 256], check::layer_sizes, "the actors' hidden layer sizes";
    critic_hidden: Vec<usize> = vec![256, 256], check::layer_sizes,
        "the critics' hidden layer sizes";
    list_len: usize = 1, check::positive_count,
        "K, the number of successive actors and their critics (1 for `td3`)";
    selection_epsilon: f64 = 0.0, check::unit,
        "SAVO and the methods that pick among proposals by Q1 (`savo-joint`, `wolpertinger`, `td3-sampling`): while exploring, the probability of executing a uniformly random proposal instead (the paper's \"epsilon critic\")";
    selection_eps_end: f64 = 0.0, check::unit,
        "the selection epsilon after its decay (0 or `selection_epsilon` when it does not decay)";
    selection_eps_decay_steps: u64 = 0, check::count,
        "acting transitions after warm-up over which the selection epsilon decays linearly to `selection_eps_end` (0: constant)";
    init: InitScheme = InitScheme::Pytorch, type_only,
        "weight init of the SAVO family (`td3`, `savo`, `savo-no-link`, `ensemble`; the others refuse other values): PyTorch's `nn.Linear` default, or `\"orthogonal\"` as the authors' code (`init_layer.py`, `mlp.py`): orthogonal hidden and FiLM weights with the ReLU gain and zero biases, output layers orthogonal with gain 0.001 (bias left at the default); summarizers keep the default, as the authors' list encoders do";
    actor_final_norm: bool = false, type_only,
        "the SAVO family: a LayerNorm (gain 1, bias 0) on each actor's last hidden layer before its output layer, the one normalization the authors' actors apply (their gain starts at U(0, 1) and their std is unbiased; ours is burn's)";
    probe_steps: Vec<u64> = Vec::new(), type_only,
        "Q-landscape probes are taken at the first evaluation at or after each of these steps";
    probe_grid: usize = 41, probe_grid_check, "grid points per action axis of a probe (2 to 201)";
}

/// A field whose type is its whole check (a field's check parses its type first).
fn type_only(_: &Value) -> Result<(), String> {
    Ok(())
}

fn flush_denormals_check(value: &Value) -> Result<(), String> {
    match value.as_bool() {
        Some(true) if !cfg!(target_arch = "x86_64") => Err("can be true on x86-64 only".into()),
        _ => Ok(()),
    }
}

fn probe_grid_check(value: &Value) -> Result<(), String> {
    match value.as_u64() {
        Some(n) if (2..=201).contains(&n) => Ok(()),
        _ => Err("must be in 2..=201".into()),
    }
}

impl TrainConfig {
    /// The defaults as a JSON object, in declaration order.
    pub fn default_map() -> Map<String, Value> {
        match serde_json::to_value(Self::default()) {
            Ok(Value::Object(map)) => map,
            _ => unreachable!("TrainConfig serializes to an object"),
        }
    }

    pub fn known_keys() -> Vec<String> {
        Self::default_map().keys().cloned().collect()
    }

    /// Whether `key` is known and takes a list as one value (so a list of lists is a grid).
    pub fn list_valued(key: &str) -> Result<bool, ConfigError> {
        Self::default_map()
            .get(key)
            .map(Value::is_array)
            .ok_or_else(|| unknown(key))
    }

    /// The value of a key a method or task declared (`Key`), as its type.
    ///
    /// Panics when `key` is not declared or its value is not a `T`: both are errors of the
    /// declaring code, since every value was checked against its declaration.
    pub fn declared<T: serde::de::DeserializeOwned>(&self, key: &str) -> T {
        let value = self
            .declared
            .get(key)
            .unwrap_or_else(|| panic!("`{key}` is not a declared key"));
        serde_json::from_value(value.clone())
            .unwrap_or_else(|e| panic!("declared key `{key}`: {e}"))
    }

    /// Checks one key's value alone, so that an error names the key it comes from.
    pub fn check_value(key: &str, value: &Value) -> Result<(), ConfigError> {
        let declaration = key_named(key).ok_or_else(|| unknown(key))?;
        (declaration.check)(value).map_err(|message| bad(key, &message))
    }

    /// Builds a config from defaults overridden by `overrides`, checking every key.
    pub fn from_overrides(overrides: &Map<String, Value>) -> Result<Checked, ConfigError> {
        let mut map = Self::default_map();
        for (key, value) in overrides {
            Self::check_value(key, value)?;
            let default = &map[key]; // known: `check_value` passed
            let value = like_default(default, value);
            map.insert(key.clone(), value);
        }
        let config: Self =
            serde_json::from_value(Value::Object(map)).map_err(|e| ConfigError::BadValue {
                key: "?".into(),
                message: e.to_string(),
            })?;
        config.check()
    }

    /// The config checked: every key in its range, and the rules between keys.
    pub fn check(self) -> Result<Checked, ConfigError> {
        self.validate()?;
        Ok(Checked(self))
    }

    pub fn to_map(&self) -> Map<String, Value> {
        match serde_json::to_value(self) {
            Ok(Value::Object(map)) => map,
            _ => unreachable!("TrainConfig serializes to an object"),
        }
    }

    /// Every key's own check, then the rules between keys.
    fn validate(&self) -> Result<(), ConfigError> {
        let values = self.to_map();
        for key in all_keys() {
            let value = values.get(key.name).ok_or_else(|| {
                bad(
                    key.name,
                    "is declared but has no value (registered after the config was made)",
                )
            })?;
            (key.check)(value).map_err(|message| bad(key.name, &message))?;
        }
        if self.buffer_size < self.batch_size {
            return Err(bad("buffer_size", "must be at least batch_size"));
        }
        if self.eps_decay_steps == 0 && self.eps_end != self.eps_start {
            return Err(bad(
                "eps_end",
                "differs from eps_start but eps_decay_steps is 0 (no decay)",
            ));
        }
        if self.selection_eps_decay_steps == 0
            && self.selection_eps_end != 0.0
            && self.selection_eps_end != self.selection_epsilon
        {
            return Err(bad(
                "selection_eps_end",
                "differs from selection_epsilon but selection_eps_decay_steps is 0 (no decay)",
            ));
        }
        Ok(())
    }
}

/// A config that passed [`TrainConfig::check`]: what the trainer, the agents and the tasks
/// take, so that no code path runs an unchecked one (linfa's checked parameters). It reads as a
/// `TrainConfig`; a change goes through [`Checked::with`], which checks again.
///
/// Nothing else makes one:
/// ```compile_fail,E0603
/// let unchecked = savo::config::Checked(savo::config::TrainConfig::default());
/// ```
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Checked(TrainConfig);

impl Checked {
    /// This config changed by `change`, checked again.
    pub fn with(self, change: impl FnOnce(&mut TrainConfig)) -> Result<Self, ConfigError> {
        let mut config = self.0;
        change(&mut config);
        config.check()
    }

    pub fn into_inner(self) -> TrainConfig {
        self.0
    }
}

impl std::ops::Deref for Checked {
    type Target = TrainConfig;

    fn deref(&self) -> &TrainConfig {
        &self.0
    }
}

impl Default for Checked {
    fn default() -> Self {
        TrainConfig::default()
            .check()
            .expect("the defaults pass their checks (config::tests)")
    }
}

/// The order keys take in a job's canonical JSON, and so in its key: `TrainConfig`'s field
/// order when jobs were first stored, whichever field or declaration holds a key now. Keys
/// declared later follow in declaration order. Append only: reordering changes job keys.
pub const CANONICAL_ORDER: &[&str] = &[
    "total_steps",
    "eval_every",
    "eval_episodes",
    "num_envs",
    "warmup_steps",
    "update_every",
    "updates_per_phase",
    "batch_size",
    "buffer_size",
    "gamma",
    "tau",
    "actor_lr",
    "critic_lr",
    "policy_delay",
    "policy_noise",
    "noise_clip",
    "noise",
    "expl_noise",
    "ou_theta",
    "ou_sigma",
    "eps_start",
    "eps_end",
    "eps_decay_steps",
    "grad_clip",
    "flush_denormals",
    "actor_hidden",
    "critic_hidden",
    "list_len",
    "summarizer",
    "summary_hidden",
    "summary_dim",
    "summary_pool",
    "conditioning",
    "shared_summarizer",
    "selection_epsilon",
    "selection_eps_end",
    "selection_eps_decay_steps",
    "successive_data",
    "noise_placement",
    "init",
    "actor_final_norm",
    "init_add",
    "landscape_seed",
    "landscape_dim",
    "landscape_bumps",
    "probe_steps",
    "probe_grid",
    "invalid_reward",
    "task_seed",
    "fixed_layout",
    "task_variant",
    "items",
    "item_noise",
    "extra_dims",
    "click_model",
    "score_skip",
    "interest_step",
    "episode_len",
    "data_dir",
    "factor_rank",
    "knn_index",
    "ivf_cells",
    "ivf_probe",
    "k_frac",
    "sample_sigma",
    "cem_population",
    "cem_elites",
    "cem_iterations",
    "greedy_samples",
    "greedy_rho",
    "greedy_entropy",
    "ou_scale",
    "summary_lr",
    "init_add_scope",
    "shared_map",
];

/// Keys of earlier releases and what replaced them.
const RENAMED: &[(&str, &str)] = &[(
    "updates_per_step",
    "`updates_per_phase` (updates per phase, one phase every `update_every` transitions)",
)];

fn unknown(key: &str) -> ConfigError {
    if let Some((_, now)) = RENAMED.iter().find(|(old, _)| *old == key) {
        return ConfigError::BadValue {
            key: key.to_string(),
            message: format!("was replaced by {now}"),
        };
    }
    let known = TrainConfig::known_keys();
    ConfigError::UnknownKey {
        key: key.to_string(),
        hint: crate::suggest::hint(key, known.iter().map(String::as_str)),
        known: known.join(", "),
    }
}

fn bad(key: &str, message: &str) -> ConfigError {
    ConfigError::BadValue {
        key: key.to_string(),
        message: message.to_string(),
    }
}

/// Parses a command-line value: JSON when it parses (numbers, lists, booleans), else a string.
pub fn parse_cli_value(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.to_string()))
}

/// Whether two hyperparameter values are the same, numbers compared as numbers (1 and 1.0
/// agree, as TOML integers and floats do in a config).
pub fn same_value(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// The meaning of `key`, from its declaration.
pub fn meaning(key: &str) -> Option<&'static str> {
    key_named(key).map(|k| k.meaning)
}

/// A hyperparameter's one declaration: its name in sweep files, its default, its check and its
/// one-line meaning. Methods and tasks declare theirs in their own files, in their registry
/// entries' `keys` (read with `Key::read`); `TrainConfig`'s fields are declared in `fields!`
/// (`FIELDS`). Validation, `savo-sweep params` and the report's labels all come from these.
#[derive(Debug, Clone, Copy)]
pub struct Key {
    pub name: &'static str,
    pub default: fn() -> Value,
    /// Ok, or why a value is refused (the error names the key).
    pub check: fn(&Value) -> Result<(), String>,
    pub meaning: &'static str,
}

impl Key {
    /// This declared key's value in `config`, as its type (`TrainConfig`'s fields, also
    /// `Key`s in `FIELDS`, are read as fields).
    pub fn read<T: serde::de::DeserializeOwned>(&self, config: &TrainConfig) -> T {
        config.declared(self.name)
    }
}

/// The checks keys share, each with the message a refused value gets.
pub mod check {
    use serde_json::Value;

    /// An integer >= 0.
    pub fn count(value: &Value) -> Result<(), String> {
        match value.as_u64() {
            Some(_) => Ok(()),
            None => Err("must be an integer >= 0".into()),
        }
    }

    /// An integer above 0.
    pub fn positive_count(value: &Value) -> Result<(), String> {
        match value.as_u64() {
            Some(n) if n > 0 => Ok(()),
            _ => Err("must be a positive integer".into()),
        }
    }

    /// A finite number above 0.
    pub fn positive(value: &Value) -> Result<(), String> {
        match value.as_f64() {
            Some(x) if x > 0.0 && x.is_finite() => Ok(()),
            _ => Err("must be a finite number > 0".into()),
        }
    }

    /// Hidden layer sizes: a non-empty list of positive integers.
    pub fn layer_sizes(value: &Value) -> Result<(), String> {
        match value.as_array() {
            Some(sizes) if !sizes.is_empty() && sizes.iter().all(|s| s.as_u64() > Some(0)) => {
                Ok(())
            }
            _ => Err("must be a non-empty list of positive sizes".into()),
        }
    }

    /// A value of `T` (an enum's name, a bool).
    pub fn parses<T: serde::de::DeserializeOwned>(value: &Value) -> Result<(), String> {
        serde_json::from_value::<T>(value.clone())
            .map(drop)
            .map_err(|e| e.to_string())
    }

    /// A number in [0, 1].
    pub fn unit(value: &Value) -> Result<(), String> {
        match value.as_f64() {
            Some(x) if (0.0..=1.0).contains(&x) => Ok(()),
            _ => Err("must be in [0, 1]".into()),
        }
    }

    /// A number in (0, 1].
    pub fn fraction(value: &Value) -> Result<(), String> {
        match value.as_f64() {
            Some(x) if x > 0.0 && x <= 1.0 => Ok(()),
            _ => Err("must be in (0, 1]".into()),
        }
    }

    /// A finite number.
    pub fn finite(value: &Value) -> Result<(), String> {
        match value.as_f64() {
            Some(x) if x.is_finite() => Ok(()),
            _ => Err("must be finite".into()),
        }
    }

    /// A finite number >= 0.
    pub fn non_negative(value: &Value) -> Result<(), String> {
        match value.as_f64() {
            Some(x) if x >= 0.0 && x.is_finite() => Ok(()),
            _ => Err("must be a finite number >= 0".into()),
        }
    }
}

/// Every key the registered methods and tasks declare, once each (entries may share one).
pub fn declared_keys() -> Vec<Key> {
    let methods = crate::agent::entries().into_iter().flat_map(|m| m.keys);
    let envs = crate::env::registry().flat_map(|e| e.keys);
    let mut keys: Vec<Key> = Vec::new();
    for key in methods.chain(envs) {
        if keys.iter().all(|k| k.name != key.name) {
            keys.push(*key);
        }
    }
    keys
}

/// `value` in its default's JSON type where the two differ only in it: a float key given as an
/// integer (`k_frac = 0`) is stored as a float, as a float field would store it, so that it
/// equals the default (job keys) and exclude rules match it.
fn like_default(default: &Value, value: &Value) -> Value {
    match (default, value.as_f64()) {
        (Value::Number(d), Some(x)) if d.is_f64() && !value.is_f64() => Value::from(x),
        _ => value.clone(),
    }
}

/// The first of `keys` whose name a hyperparameter already has, or that `keys` repeats.
pub fn taken(keys: &[Key]) -> Option<&'static str> {
    let known = TrainConfig::known_keys();
    keys.iter()
        .enumerate()
        .map(|(i, k)| (i, k.name))
        .find_map(|(i, name)| {
            let repeated = keys[..i].iter().any(|k| k.name == name);
            (repeated || known.iter().any(|k| k == name)).then_some(name)
        })
}

/// Every key: `TrainConfig`'s fields, then the keys methods and tasks declare.
pub fn all_keys() -> Vec<Key> {
    FIELDS.iter().copied().chain(declared_keys()).collect()
}

fn key_named(name: &str) -> Option<Key> {
    all_keys().into_iter().find(|k| k.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn defaults_round_trip_and_validate() {
        let config = TrainConfig::from_overrides(&Map::new()).unwrap();
        assert_eq!(config.into_inner(), TrainConfig::default());
        assert_eq!(Checked::default(), TrainConfig::default().check().unwrap());
        assert!(TrainConfig::known_keys().contains(&"list_len".to_string()));
    }

    #[test]
    fn a_checked_config_changes_only_through_another_check() {
        let config = Checked::default().with(|c| c.gamma = 0.5).unwrap();
        assert_eq!(config.gamma, 0.5);
        let err = config.with(|c| c.gamma = 1.5).unwrap_err();
        assert_eq!(err.to_string(), "hyperparameter `gamma`: must be in [0, 1]");
        let mut unchecked = TrainConfig::default();
        unchecked.declared.insert("summarizer".into(), json!("rnn"));
        let err = unchecked.check().unwrap_err();
        assert_eq!(err.key(), "summarizer", "{err}");
    }

    #[test]
    fn errors_name_the_key() {
        let err = TrainConfig::check_value("gamma", &json!("high")).unwrap_err();
        assert!(matches!(&err, ConfigError::BadValue { key, .. } if key == "gamma"));
        let err = TrainConfig::check_value("gamma", &json!(1.5)).unwrap_err();
        assert_eq!(err.to_string(), "hyperparameter `gamma`: must be in [0, 1]");
        let err = TrainConfig::check_value("lr", &json!(1)).unwrap_err();
        assert!(err.to_string().contains("known: total_steps"), "{err}");
        let err = TrainConfig::check_value("updates_per_step", &json!(2)).unwrap_err();
        assert!(err.to_string().contains("`updates_per_phase`"), "{err}");
        let err = TrainConfig::check_value("noise", &json!("pink")).unwrap_err();
        assert!(err.to_string().contains("`gaussian`"), "{err}");
    }

    #[test]
    fn list_valued_keys_come_from_defaults() {
        assert!(TrainConfig::list_valued("actor_hidden").unwrap());
        assert!(!TrainConfig::list_valued("list_len").unwrap());
        assert!(TrainConfig::list_valued("nope").is_err());
    }

    #[test]
    fn cli_values_parse_as_json_or_string() {
        assert_eq!(parse_cli_value("3"), json!(3));
        assert_eq!(parse_cli_value("[64, 32]"), json!([64, 32]));
        assert_eq!(parse_cli_value("ou"), json!("ou"));
    }

    #[test]
    fn every_key_is_declared_once_with_a_meaning_and_a_default_it_accepts() {
        let mut declared: Vec<&str> = all_keys().iter().map(|k| k.name).collect();
        declared.sort();
        let mut keys = TrainConfig::known_keys();
        keys.sort();
        assert_eq!(
            declared, keys,
            "the declarations list each key, and only keys"
        );
        for key in all_keys() {
            assert!(!key.meaning.is_empty(), "{}", key.name);
            assert_eq!(
                (key.check)(&(key.default)()),
                Ok(()),
                "{}'s default",
                key.name
            );
        }
        for key in declared_keys() {
            assert!(
                FIELDS.iter().all(|f| f.name != key.name),
                "{} is a field and a declaration",
                key.name
            );
        }
        let defaults = TrainConfig::default_map();
        for field in FIELDS {
            assert_eq!(defaults[field.name], (field.default)(), "{}", field.name);
        }
    }

    #[test]
    fn a_field_value_of_the_wrong_type_or_range_is_refused_by_its_declaration() {
        let refused = |key: &str, value: Value| TrainConfig::check_value(key, &value).unwrap_err();
        assert!(
            refused("batch_size", json!(-1))
                .to_string()
                .contains("batch_size")
        );
        assert!(
            refused("actor_hidden", json!([64, 0]))
                .to_string()
                .contains("positive sizes")
        );
        assert!(
            refused("probe_grid", json!(1))
                .to_string()
                .contains("2..=201")
        );
        assert!(refused("actor_lr", json!(0.0)).to_string().contains("> 0"));
        assert!(refused("tau", json!(0)).to_string().contains("(0, 1]"));
        let err = TrainConfig::from_overrides(&Map::from_iter([
            ("batch_size".to_string(), json!(512)),
            ("buffer_size".to_string(), json!(100)),
        ]))
        .unwrap_err();
        assert_eq!(err.key(), "buffer_size", "{err}");
        // The rule reads the job's own batch size, not the default's.
        let small = TrainConfig::from_overrides(&Map::from_iter([
            ("batch_size".to_string(), json!(64)),
            ("buffer_size".to_string(), json!(100)),
        ]))
        .unwrap();
        assert_eq!((small.batch_size, small.buffer_size), (64, 100));
        // A key checked beside others is named itself.
        let err = Checked::default().with(|c| c.ou_sigma = -1.0).unwrap_err();
        assert_eq!(err.key(), "ou_sigma", "{err}");
    }
}
