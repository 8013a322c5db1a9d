//! Hyperparameters of one training job, with SPEC defaults.
//!
//! Sweep files, `--set key=value` and the database all speak this one flat namespace. Every
//! key is declared once, with its type, default, check and meaning: `TrainConfig`'s fields
//! (the run keys, the TD3 base and the keys several methods share) in `fields!` here, and each
//! method's and task's own in its file, as a typed struct made by [`params!`]. A [`Schema`]
//! lists them all; the top of the crate builds it from the catalog's entries (`Catalog::schema`), so
//! this module, at the bottom, knows none. A `TrainConfig` is unchecked; [`Schema::resolve`]
//! and [`TrainConfig::check`] turn one into a [`Checked`], the only kind the trainer, the
//! agents and the tasks take.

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
            /// The keys that methods and tasks declare in their own files ([`params!`]), by
            /// name: read as their typed structs (`of`). A key left out reads as its default;
            /// a config that [`Schema::resolve`] made sets every key. A job's canonical JSON
            /// orders them by `CANONICAL_ORDER`, where the keys that were fields before keep
            /// their place.
            #[serde(flatten)]
            pub declared: Map<String, Value>,
        }

        /// The fields' defaults, and no declared key: each reads as its own default.
        impl Default for TrainConfig {
            fn default() -> Self {
                Self {
                    $($name: $default,)*
                    declared: Map::new(),
                }
            }
        }

        /// The run keys, the TD3 base and the keys several methods share, in field order.
        pub const FIELDS: &[Key] = &[$($crate::config::key!($name: $ty = $default, $check, $meaning)),*];
    };
}

/// One [`Key`] from a declaration: its name, its type (a value must parse as it before its
/// check runs), its default, its check and its meaning.
#[doc(hidden)]
#[macro_export]
macro_rules! __config_key {
    ($name:ident: $ty:ty = $default:expr, $check:expr, $meaning:literal) => {
        $crate::config::Key {
            name: stringify!($name),
            ty: stringify!($ty),
            default: || {
                let default: $ty = $default;
                $crate::config::__json::to_value(default).expect("a default serializes")
            },
            check: |value| {
                $crate::config::__json::from_value::<$ty>(value.clone())
                    .map_err(|e| e.to_string())?;
                let check: fn(&$crate::config::__json::Value) -> Result<(), String> = $check;
                check(value)
            },
            meaning: $meaning,
        }
    };
}
#[doc(inline)]
pub use super::__config_key as key;
#[doc(hidden)]
pub use serde_json as __json;

/// Declares a method's or a task's parameters once: a typed struct whose fields are named as
/// the keys in sweep files, its defaults, its [`Key`]s (`KEYS`: name, type, default, check and
/// meaning, for validation, `savo-sweep params` and the reference page) and `of`, which reads
/// the struct from a config (a key the job leaves out reads as its default). Each field is
/// `name: type = default, check, "meaning";`, as `TrainConfig`'s own.
///
/// ```
/// savo::config::params! {
///     /// The search's settings.
///     pub struct SearchParams {
///         search_width: usize = 8, savo::config::check::positive_count, "candidates per step";
///     }
/// }
/// let config = savo::config::TrainConfig::default();
/// assert_eq!(SearchParams::of(&config).search_width, 8);
/// assert_eq!(SearchParams::KEYS[0].name, "search_width");
/// ```
#[doc(hidden)]
#[macro_export]
macro_rules! __config_params {
    (
        $(#[$attr:meta])*
        $vis:vis struct $params:ident {
            $($name:ident: $ty:ty = $default:expr, $check:expr, $meaning:literal;)*
        }
    ) => {
        $(#[$attr])*
        #[derive(Debug, Clone, PartialEq)]
        $vis struct $params {
            $(#[doc = $meaning] pub $name: $ty,)*
        }

        impl Default for $params {
            fn default() -> Self {
                Self { $($name: $default,)* }
            }
        }

        impl $params {
            /// The declarations of these parameters' keys, in field order.
            pub const KEYS: &'static [$crate::config::Key] =
                &[$($crate::config::key!($name: $ty = $default, $check, $meaning)),*];

            /// These parameters as `config` sets them (a key it leaves out reads as its
            /// default).
            pub fn of(config: &$crate::config::TrainConfig) -> Self {
                Self { $($name: config.declared_or(stringify!($name), || $default),)* }
            }
        }
    };
}
#[doc(inline)]
pub use super::__config_params as params;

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
    noise: NoiseKind = NoiseKind::Gaussian, check::type_only,
        "exploration noise: `\"gaussian\"` (std `expl_noise`) or `\"ou\"` (Ornstein-Uhlenbeck, `ou_theta` and `ou_sigma`, as the paper's Algorithm 1)";
    expl_noise: f64 = 0.1, check::non_negative,
        "Gaussian exploration std, as a fraction of the action range";
    ou_theta: f64 = 0.15, check::non_negative, "Ornstein-Uhlenbeck exploration: mean reversion";
    ou_sigma: f64 = 0.2, check::non_negative, "Ornstein-Uhlenbeck exploration: std";
    ou_scale: OuScale = OuScale::Output, check::type_only,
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
    init: InitScheme = InitScheme::Pytorch, check::type_only,
        "weight init of the SAVO family (`td3`, `savo`, `savo-no-link`, `ensemble`; the others refuse other values): PyTorch's `nn.Linear` default, or `\"orthogonal\"` as the authors' code (`init_layer.py`, `mlp.py`): orthogonal hidden and FiLM weights with the ReLU gain and zero biases, output layers orthogonal with gain 0.001 (bias left at the default); summarizers keep the default, as the authors' list encoders do";
    actor_final_norm: bool = false, check::type_only,
        "the SAVO family: a LayerNorm (gain 1, bias 0) on each actor's last hidden layer before its output layer, the one normalization the authors' actors apply (their gain starts at U(0, 1) and their std is unbiased; ours is burn's)";
    probe_steps: Vec<u64> = Vec::new(), check::type_only,
        "Q-landscape probes are taken at the first evaluation at or after each of these steps";
    probe_grid: usize = 41, probe_grid_check, "grid points per action axis of a probe (2 to 201)";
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
    /// The value of a key a method or task declared, as its type: the job's, or `default`
    /// where the job leaves it out.
    ///
    /// Panics when the value is not a `T`: an error of the declaring code, since every value
    /// entering a config is checked against its declaration ([`Schema`]) and an agent or a
    /// task is built only after its own keys' values passed their checks.
    pub fn declared_or<T: serde::de::DeserializeOwned>(
        &self,
        key: &str,
        default: impl FnOnce() -> T,
    ) -> T {
        match self.declared.get(key) {
            None => default(),
            Some(value) => serde_json::from_value(value.clone())
                .unwrap_or_else(|e| panic!("declared key `{key}`: {e}")),
        }
    }

    /// The config checked: every field in its range, and the rules between fields. The
    /// declared keys' values are checked where they enter ([`Schema::check`]) and again by
    /// their method or task before it is built ([`check_declared`]).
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

    /// Every field's own check, then the rules between fields.
    fn validate(&self) -> Result<(), ConfigError> {
        let values = self.to_map();
        for key in FIELDS {
            (key.check)(&values[key.name]).map_err(|message| bad(key.name, &message))?;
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

/// Checks the values `config` sets for `keys` (a method's or a task's own): the first refused
/// is named with why.
pub fn check_declared(config: &TrainConfig, keys: &[Key]) -> Result<(), ConfigError> {
    for key in keys {
        if let Some(value) = config.declared.get(key.name) {
            (key.check)(value).map_err(|message| bad(key.name, &message))?;
        }
    }
    Ok(())
}

/// Every hyperparameter a job can set: `TrainConfig`'s fields and the keys the catalog's
/// methods and tasks declare. The top of the crate composes it from the registries
/// (`Catalog::schema`) and hands it down, so that this module knows no registry.
#[derive(Debug, Clone)]
pub struct Schema {
    /// The fields, then the declared keys, each name once.
    keys: Vec<Key>,
}

impl Schema {
    /// The fields and `declared` (a name declared twice, by two entries sharing a key, counts
    /// once: the first declaration).
    pub fn new(declared: impl IntoIterator<Item = Key>) -> Self {
        let mut keys: Vec<Key> = FIELDS.to_vec();
        for key in declared {
            if keys.iter().all(|k| k.name != key.name) {
                keys.push(key);
            }
        }
        Self { keys }
    }

    /// Every key, the fields first.
    pub fn keys(&self) -> &[Key] {
        &self.keys
    }

    pub fn key(&self, name: &str) -> Option<&Key> {
        self.keys.iter().find(|k| k.name == name)
    }

    /// The meaning of `key`, from its declaration.
    pub fn meaning(&self, name: &str) -> Option<&'static str> {
        self.key(name).map(|k| k.meaning)
    }

    /// Every key's default, in declaration order.
    pub fn default_map(&self) -> Map<String, Value> {
        self.keys
            .iter()
            .map(|k| (k.name.to_string(), (k.default)()))
            .collect()
    }

    pub fn known_keys(&self) -> Vec<String> {
        self.keys.iter().map(|k| k.name.to_string()).collect()
    }

    /// Whether `key` is known and takes a list as one value (so a list of lists is a grid).
    pub fn list_valued(&self, name: &str) -> Result<bool, ConfigError> {
        self.key(name)
            .map(|k| (k.default)().is_array())
            .ok_or_else(|| self.unknown(name))
    }

    /// Checks one key's value alone, so that an error names the key it comes from.
    pub fn check_value(&self, name: &str, value: &Value) -> Result<(), ConfigError> {
        let key = self.key(name).ok_or_else(|| self.unknown(name))?;
        (key.check)(value).map_err(|message| bad(name, &message))
    }

    /// Builds a config from the defaults overridden by `overrides`, checking every key. Every
    /// declared key is set (to its default where `overrides` leaves it out), so that a stored
    /// config lists every key.
    pub fn resolve(&self, overrides: &Map<String, Value>) -> Result<Checked, ConfigError> {
        let mut map = self.default_map();
        for (key, value) in overrides {
            self.check_value(key, value)?;
            let value = like_default(&map[key], value); // known: `check_value` passed
            map.insert(key.clone(), value);
        }
        let config: TrainConfig =
            serde_json::from_value(Value::Object(map)).map_err(|e| ConfigError::BadValue {
                key: "?".into(),
                message: e.to_string(),
            })?;
        config.check()
    }

    /// `config` checked against every declaration: no unknown key, every declared value
    /// accepted, then the fields and their rules.
    pub fn check(&self, config: TrainConfig) -> Result<Checked, ConfigError> {
        for (name, value) in &config.declared {
            self.check_value(name, value)?;
        }
        config.check()
    }

    fn unknown(&self, key: &str) -> ConfigError {
        if let Some((_, now)) = RENAMED.iter().find(|(old, _)| *old == key) {
            return ConfigError::BadValue {
                key: key.to_string(),
                message: format!("was replaced by {now}"),
            };
        }
        let known = self.known_keys();
        ConfigError::UnknownKey {
            key: key.to_string(),
            hint: crate::suggest::hint(key, known.iter().map(String::as_str)),
            known: known.join(", "),
        }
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

/// The fields that a method may list in its `shared_keys` (K and the selection epsilon), and
/// so the only fields that some jobs do not read: every other field is read by every job. A
/// job key hashes the keys its job reads, so changing this list changes keys (a new
/// `train::KEY_SCHEME`); each is claimed by a built-in method (`agent` tests), so that a
/// method added later changes no other method's keys.
pub const CLAIMABLE: &[&str] = &[
    "list_len",
    "selection_epsilon",
    "selection_eps_end",
    "selection_eps_decay_steps",
];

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
    "selection_critic",
];

/// Keys of earlier releases and what replaced them.
const RENAMED: &[(&str, &str)] = &[(
    "updates_per_step",
    "`updates_per_phase` (updates per phase, one phase every `update_every` transitions)",
)];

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

/// A hyperparameter's one declaration: its name in sweep files, its default, its check and its
/// one-line meaning. Methods and tasks declare theirs in their own files with [`params!`]
/// (their structs' `KEYS`, listed in their registry entries); `TrainConfig`'s fields are
/// declared in `fields!` (`FIELDS`). Validation, `savo-sweep params` and the report's labels
/// all come from these, through a [`Schema`].
#[derive(Debug, Clone, Copy)]
pub struct Key {
    pub name: &'static str,
    /// The Rust type a value parses as (`usize`, `Vec<usize>`, an enum's name).
    pub ty: &'static str,
    pub default: fn() -> Value,
    /// Ok, or why a value is refused (the error names the key).
    pub check: fn(&Value) -> Result<(), String>,
    pub meaning: &'static str,
}

impl Key {
    /// What a value is, in sweep files' terms: `integer`, `number`, `bool`, `string`, `list`,
    /// or `name` (one of an enum's names, which the meaning lists).
    pub fn kind(&self) -> &'static str {
        match self.ty {
            "usize" | "u64" | "u32" | "u16" | "u8" | "isize" | "i64" | "i32" | "i16" | "i8" => {
                "integer"
            }
            "f64" | "f32" => "number",
            "bool" => "bool",
            "String" => "string",
            ty if ty.starts_with("Vec<") => "list",
            _ => "name",
        }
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

    /// Any value of the key's type (an enum's name, a bool): a declaration parses its type
    /// before its check runs.
    pub fn type_only(_: &Value) -> Result<(), String> {
        Ok(())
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

/// `value` in its default's JSON type where the two differ only in it: a float key given as an
/// integer (`k_frac = 0`) is stored as a float, as a float field would store it, so that it
/// equals the default (job keys) and exclude rules match it.
fn like_default(default: &Value, value: &Value) -> Value {
    match (default, value.as_f64()) {
        (Value::Number(d), Some(x)) if d.is_f64() && !value.is_f64() => Value::from(x),
        _ => value.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    params! {
        /// A component's parameters, as a method or a task declares them.
        struct Probe {
            probe_width: usize = 4, check::positive_count, "a width";
            probe_rate: f64 = 0.5, check::unit, "a rate";
        }
    }

    /// The fields and `Probe`'s keys: what the catalog composes from the registries.
    fn schema() -> Schema {
        Schema::new(Probe::KEYS.iter().copied())
    }

    #[test]
    fn defaults_round_trip_and_validate() {
        let resolved = schema().resolve(&Map::new()).unwrap().into_inner();
        assert_eq!(resolved.declared["probe_width"], json!(4));
        assert_eq!(Probe::of(&resolved), Probe::default());
        let fields_only = Schema::new([]).resolve(&Map::new()).unwrap();
        assert_eq!(fields_only.into_inner(), TrainConfig::default());
        assert_eq!(Checked::default(), TrainConfig::default().check().unwrap());
        assert!(schema().known_keys().contains(&"list_len".to_string()));
    }

    #[test]
    fn declared_parameters_read_as_their_struct_with_defaults_for_keys_left_out() {
        assert_eq!(Probe::of(&TrainConfig::default()), Probe::default());
        let mut config = TrainConfig::default();
        config.declared.insert("probe_rate".into(), json!(0.25));
        let read = Probe::of(&config);
        assert_eq!((read.probe_width, read.probe_rate), (4, 0.25));
        // Defaults keep their JSON type: a float default stays a float (job keys hash it).
        assert_eq!((Probe::KEYS[1].default)(), json!(0.5));
        assert!((Probe::KEYS[0].default)().is_u64());
        let err = schema()
            .check_value("probe_width", &json!(1.5))
            .unwrap_err();
        assert_eq!(err.key(), "probe_width", "{err}");
    }

    #[test]
    fn a_checked_config_changes_only_through_another_check() {
        let config = Checked::default().with(|c| c.gamma = 0.5).unwrap();
        assert_eq!(config.gamma, 0.5);
        let err = config.with(|c| c.gamma = 1.5).unwrap_err();
        assert_eq!(err.to_string(), "hyperparameter `gamma`: must be in [0, 1]");
        let mut unchecked = TrainConfig::default();
        unchecked.declared.insert("probe_width".into(), json!(0));
        let err = schema().check(unchecked.clone()).unwrap_err();
        assert_eq!(err.key(), "probe_width", "{err}");
        // Its component refuses it too before it is built (`Catalog::validate`, `EnvEntry::build`).
        let err = check_declared(&unchecked, Probe::KEYS).unwrap_err();
        assert_eq!(err.key(), "probe_width", "{err}");
        unchecked.declared.insert("probe_size".into(), json!(1));
        unchecked.declared.remove("probe_width");
        let err = schema().check(unchecked).unwrap_err();
        assert!(matches!(&err, ConfigError::UnknownKey { key, .. } if key == "probe_size"));
    }

    #[test]
    fn errors_name_the_key() {
        let schema = schema();
        let err = schema.check_value("gamma", &json!("high")).unwrap_err();
        assert!(matches!(&err, ConfigError::BadValue { key, .. } if key == "gamma"));
        let err = schema.check_value("gamma", &json!(1.5)).unwrap_err();
        assert_eq!(err.to_string(), "hyperparameter `gamma`: must be in [0, 1]");
        let err = schema.check_value("lr", &json!(1)).unwrap_err();
        assert!(err.to_string().contains("known: total_steps"), "{err}");
        let err = schema
            .check_value("updates_per_step", &json!(2))
            .unwrap_err();
        assert!(err.to_string().contains("`updates_per_phase`"), "{err}");
        let err = schema.check_value("noise", &json!("pink")).unwrap_err();
        assert!(err.to_string().contains("`gaussian`"), "{err}");
    }

    #[test]
    fn list_valued_keys_come_from_defaults() {
        let schema = schema();
        assert!(schema.list_valued("actor_hidden").unwrap());
        assert!(!schema.list_valued("list_len").unwrap());
        assert!(schema.list_valued("nope").is_err());
    }

    #[test]
    fn cli_values_parse_as_json_or_string() {
        assert_eq!(parse_cli_value("3"), json!(3));
        assert_eq!(parse_cli_value("[64, 32]"), json!([64, 32]));
        assert_eq!(parse_cli_value("ou"), json!("ou"));
    }

    #[test]
    fn a_key_declared_twice_counts_once() {
        let twice = Schema::new(Probe::KEYS.iter().chain(Probe::KEYS).copied());
        assert_eq!(twice.keys().len(), FIELDS.len() + 2);
    }

    #[test]
    fn a_keys_kind_comes_from_its_type() {
        let kind = |name| schema().key(name).unwrap().kind();
        assert_eq!(kind("probe_width"), "integer");
        assert_eq!(kind("probe_rate"), "number");
        assert_eq!(kind("actor_hidden"), "list");
        assert_eq!(kind("noise"), "name");
        assert_eq!(kind("flush_denormals"), "bool");
    }

    #[test]
    fn every_field_has_a_meaning_and_a_default_it_accepts() {
        let defaults = TrainConfig::default().to_map();
        for field in FIELDS {
            assert!(!field.meaning.is_empty(), "{}", field.name);
            assert_eq!((field.check)(&(field.default)()), Ok(()), "{}", field.name);
            assert_eq!(defaults[field.name], (field.default)(), "{}", field.name);
        }
    }

    #[test]
    fn a_field_value_of_the_wrong_type_or_range_is_refused_by_its_declaration() {
        let schema = schema();
        let refused = |key: &str, value: Value| schema.check_value(key, &value).unwrap_err();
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
        let err = schema
            .resolve(&Map::from_iter([
                ("batch_size".to_string(), json!(512)),
                ("buffer_size".to_string(), json!(100)),
            ]))
            .unwrap_err();
        assert_eq!(err.key(), "buffer_size", "{err}");
        // The rule reads the job's own batch size, not the default's.
        let small = schema
            .resolve(&Map::from_iter([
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
