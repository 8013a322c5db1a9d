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
    #[error("unknown hyperparameter `{key}`; known: {known}")]
    UnknownKey { key: String, known: String },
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
// Unknown keys are refused by `check_value`, before anything is deserialized (serde cannot
// deny them beside a flattened map).
#[serde(default)]
pub struct TrainConfig {
    /// Environment transitions to train for (summed over the vectorized copies).
    pub total_steps: u64,
    /// Evaluate every this many transitions, at step 0 (untrained) and at the end.
    pub eval_every: u64,
    /// Noise-free evaluation episodes, on a separately seeded env (seed + 100).
    pub eval_episodes: usize,
    /// Copies of the env stepped together.
    pub num_envs: usize,
    /// Uniformly random actions before learning starts.
    pub warmup_steps: u64,
    /// After warm-up, an update phase of `updates_per_phase` gradient updates runs every
    /// `update_every` transitions (summed over copies): 1 and 1 is one update per transition,
    /// the paper's epochs are e.g. 1250 and 50 (0.04 per transition).
    pub update_every: u64,
    pub updates_per_phase: usize,
    pub batch_size: usize,
    pub buffer_size: usize,
    pub gamma: f64,
    /// Polyak averaging rate of the target networks.
    pub tau: f64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// Actor and target updates happen every `policy_delay` critic updates.
    pub policy_delay: usize,
    /// Target policy smoothing noise, as a fraction of the action range.
    pub policy_noise: f64,
    pub noise_clip: f64,
    pub noise: NoiseKind,
    /// Gaussian exploration standard deviation (fraction of the action range).
    pub expl_noise: f64,
    pub ou_theta: f64,
    pub ou_sigma: f64,
    /// Exploration noise is scaled by epsilon, decaying linearly from `eps_start` to `eps_end`
    /// over `eps_decay_steps` transitions after warm-up (0: constant `eps_start`).
    pub eps_start: f64,
    pub eps_end: f64,
    pub eps_decay_steps: u64,
    /// Global gradient-norm clip (0 disables).
    pub grad_clip: f64,
    /// Subnormal floats flushed to zero on the job's thread (x86-64's FTZ and DAZ).
    pub flush_denormals: bool,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    /// K, the number of successive actor-critic modules (1 for TD3).
    pub list_len: usize,
    /// SAVO and the methods that pick among proposals by Q1: while exploring, the probability
    /// of executing a uniformly random proposal instead (the paper's "epsilon critic"). With
    /// `selection_eps_decay_steps` > 0 it decays linearly to `selection_eps_end` over that many
    /// acting transitions after warm-up.
    pub selection_epsilon: f64,
    pub selection_eps_end: f64,
    pub selection_eps_decay_steps: u64,
    /// Weight initialization of every network, `"pytorch"` or `"orthogonal"` (the authors').
    pub init: InitScheme,
    /// A LayerNorm on each actor's pre-tanh output (the authors' `WOLP_if_actor_norm_final`).
    pub actor_final_norm: bool,
    /// Q-landscape probes are taken at the first evaluation at or after each of these steps.
    pub probe_steps: Vec<u64>,
    /// Grid points per action axis of a probe.
    pub probe_grid: usize,
    /// The keys that methods and tasks declare in their own files (`Key`), by name: read
    /// with `Key::read`. A job's canonical JSON orders them by `CANONICAL_ORDER`, where the
    /// keys that were fields before keep their place.
    #[serde(flatten)]
    pub declared: Map<String, Value>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            total_steps: 100_000,
            eval_every: 5_000,
            eval_episodes: 10,
            num_envs: 1,
            warmup_steps: 10_000,
            update_every: 1,
            updates_per_phase: 1,
            batch_size: 256,
            buffer_size: 1_000_000,
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            policy_delay: 2,
            policy_noise: 0.2,
            noise_clip: 0.5,
            noise: NoiseKind::Gaussian,
            expl_noise: 0.1,
            ou_theta: 0.15,
            ou_sigma: 0.2,
            eps_start: 1.0,
            eps_end: 1.0,
            eps_decay_steps: 0,
            grad_clip: 1.0,
            flush_denormals: false,
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            list_len: 1,
            selection_epsilon: 0.0,
            selection_eps_end: 0.0,
            selection_eps_decay_steps: 0,
            init: InitScheme::Pytorch,
            actor_final_norm: false,
            probe_steps: Vec::new(),
            probe_grid: 41,
            declared: declared_keys()
                .into_iter()
                .map(|key| (key.name.to_string(), (key.default)()))
                .collect(),
        }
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
        let mut map = Self::default_map();
        if !map.contains_key(key) {
            return Err(unknown(key));
        }
        if let Some(declared) = declared_key(key) {
            return (declared.check)(value).map_err(|message| bad(key, &message));
        }
        map.insert(key.to_string(), value.clone());
        let config: Self =
            serde_json::from_value(Value::Object(map)).map_err(|e| ConfigError::BadValue {
                key: key.to_string(),
                message: e.to_string(),
            })?;
        config.validate_key(key)
    }

    /// Builds a config from defaults overridden by `overrides`, checking every key.
    pub fn from_overrides(overrides: &Map<String, Value>) -> Result<Checked, ConfigError> {
        let mut map = Self::default_map();
        for (key, value) in overrides {
            Self::check_value(key, value)?;
            let value = match declared_key(key) {
                Some(declared) => like_default(&(declared.default)(), value),
                None => value.clone(),
            };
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

    /// Range checks of every key, then the checks that involve several keys.
    fn validate(&self) -> Result<(), ConfigError> {
        for key in Self::known_keys() {
            self.validate_key(&key)?;
        }
        for key in declared_keys() {
            let value = self.declared.get(key.name).ok_or_else(|| {
                bad(
                    key.name,
                    "is declared but has no value (registered after the config was made)",
                )
            })?;
            (key.check)(value).map_err(|message| bad(key.name, &message))?;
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

    fn validate_key(&self, key: &str) -> Result<(), ConfigError> {
        let positive = |v: f64| v > 0.0 && v.is_finite();
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        let ok = match key {
            "total_steps" | "eval_every" => self.total_steps > 0 && self.eval_every > 0,
            "eval_episodes" => self.eval_episodes > 0,
            "num_envs" => self.num_envs > 0,
            "update_every" | "updates_per_phase" => {
                self.update_every > 0 && self.updates_per_phase > 0
            }
            "batch_size" => self.batch_size > 0,
            "buffer_size" => self.buffer_size >= self.batch_size.max(1),
            "gamma" => unit(self.gamma),
            "tau" => self.tau > 0.0 && self.tau <= 1.0,
            "actor_lr" => positive(self.actor_lr),
            "critic_lr" => positive(self.critic_lr),
            "policy_delay" => self.policy_delay > 0,
            "policy_noise" | "noise_clip" | "expl_noise" | "ou_theta" | "ou_sigma" => [
                self.policy_noise,
                self.noise_clip,
                self.expl_noise,
                self.ou_theta,
                self.ou_sigma,
            ]
            .iter()
            .all(|v| *v >= 0.0 && v.is_finite()),
            "eps_start" | "eps_end" => unit(self.eps_start) && unit(self.eps_end),
            "grad_clip" => self.grad_clip >= 0.0 && self.grad_clip.is_finite(),
            "actor_hidden" | "critic_hidden" => {
                !self.actor_hidden.is_empty()
                    && !self.critic_hidden.is_empty()
                    && self
                        .actor_hidden
                        .iter()
                        .chain(&self.critic_hidden)
                        .all(|h| *h > 0)
            }
            "list_len" => self.list_len > 0,
            "probe_grid" => (2..=201).contains(&self.probe_grid),
            "selection_epsilon" | "selection_eps_end" => {
                unit(self.selection_epsilon) && unit(self.selection_eps_end)
            }
            "flush_denormals" => !self.flush_denormals || cfg!(target_arch = "x86_64"),
            _ => true,
        };
        if ok {
            Ok(())
        } else {
            Err(bad(key, &range_of(key)))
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

fn range_of(key: &str) -> String {
    match key {
        "gamma" | "eps_start" | "eps_end" | "selection_epsilon" | "selection_eps_end" => {
            "must be in [0, 1]".into()
        }
        "tau" => "must be in (0, 1]".into(),
        "buffer_size" => "must be at least batch_size".into(),
        "probe_grid" => "must be in 2..=201".into(),
        "actor_hidden" | "critic_hidden" => "must be a non-empty list of positive sizes".into(),
        "flush_denormals" => "can be true on x86-64 only".into(),
        "grad_clip" | "policy_noise" | "noise_clip" | "expl_noise" | "ou_theta" | "ou_sigma" => {
            "must be a finite number >= 0".into()
        }
        _ => "must be positive".into(),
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
    ConfigError::UnknownKey {
        key: key.to_string(),
        known: TrainConfig::known_keys().join(", "),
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

/// Every hyperparameter's one-line meaning, by groups of keys documented together: the
/// `params` listing and the README's table (`savo-sweep params --markdown`) come from here.
pub const KEY_DOCS: &[(&[&str], &str)] = &[
    (&["total_steps"], "env transitions (summed over copies)"),
    (
        &["eval_every"],
        "evaluate every this many transitions, and at step 0",
    ),
    (
        &["eval_episodes"],
        "noise-free episodes on an env seeded seed + 100",
    ),
    (&["num_envs"], "copies of the env stepped together"),
    (&["warmup_steps"], "uniform random actions before learning"),
    (
        &["update_every", "updates_per_phase"],
        "after warm-up, a phase of `updates_per_phase` gradient updates every `update_every` transitions (summed over copies): 1 and 1 is one update per transition; the paper's epochs are 2000 and 20 (Mine World), 1250 and 50 (MuJoCo), 1000 and 20 (RecSim). `updates_per_step` of earlier releases is `updates_per_phase` at `update_every = 1`",
    ),
    (&["batch_size", "buffer_size"], "replay"),
    (&["gamma", "tau"], "discount, Polyak rate"),
    (&["actor_lr", "critic_lr"], "Adam (epsilon 1e-8)"),
    (&["grad_clip"], "global gradient-norm clip, 0 disables"),
    (
        &["flush_denormals"],
        "flush subnormal floats to zero on the job's thread (x86-64 FTZ/DAZ): about 25% faster training where Adam's second moments get tiny, other curves",
    ),
    (
        &["policy_delay", "policy_noise", "noise_clip"],
        "TD3's delay and target smoothing",
    ),
    (
        &["noise", "expl_noise", "ou_theta", "ou_sigma"],
        "exploration: `\"gaussian\"` (std `expl_noise`) or `\"ou\"` (Ornstein-Uhlenbeck, `ou_theta` and `ou_sigma`)",
    ),
    (
        &["eps_start", "eps_end", "eps_decay_steps"],
        "linear scale of the exploration noise after warm-up",
    ),
    (&["actor_hidden", "critic_hidden"], "hidden layer sizes"),
    (
        &["list_len"],
        "K, the number of successive actors (1 for `td3`)",
    ),
    (
        &[
            "selection_epsilon",
            "selection_eps_end",
            "selection_eps_decay_steps",
        ],
        "SAVO and the methods that pick among proposals by Q1 (`savo-joint`, `wolpertinger`, `td3-sampling`): while exploring, the probability of executing a uniformly random proposal instead (the paper's \"epsilon critic\"), decaying linearly to `selection_eps_end` over that many acting transitions after warm-up (0: constant)",
    ),
    (
        &["init"],
        "weight init of the SAVO family (`td3`, `savo`, `savo-no-link`, `ensemble`; the others refuse other values): PyTorch's `nn.Linear` default, or `\"orthogonal\"` as the authors' code (`init_layer.py`, `mlp.py`): orthogonal hidden and FiLM weights with the ReLU gain and zero biases, output layers orthogonal with gain 0.001 (bias left at the default); summarizers keep the default, as the authors' list encoders do",
    ),
    (
        &["actor_final_norm"],
        "the SAVO family: a LayerNorm (gain 1, bias 0) on each actor's last hidden layer before its output layer, the one normalization the authors' actors apply (their gain starts at U(0, 1) and their std is unbiased; ours is burn's)",
    ),
    (
        &["probe_steps", "probe_grid"],
        "when to store Q-landscape probes, and their grid points per axis",
    ),
];

/// Whether two hyperparameter values are the same, numbers compared as numbers (1 and 1.0
/// agree, as TOML integers and floats do in a config).
pub fn same_value(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// The meaning of `key`: its group's line in [`KEY_DOCS`].
pub fn meaning(key: &str) -> Option<&'static str> {
    KEY_DOCS
        .iter()
        .find(|(keys, _)| keys.contains(&key))
        .map(|(_, meaning)| *meaning)
        .or_else(|| declared_key(key).map(|k| k.meaning))
}

/// A hyperparameter that a method or task declares in its own file, in its registry entry's
/// `keys`: its name in sweep files, its default, its check and its one-line meaning. Its value
/// is read with `TrainConfig::declared`; validation, `savo-sweep params` and the report's
/// labels all come from this one declaration.
#[derive(Debug, Clone, Copy)]
pub struct Key {
    pub name: &'static str,
    pub default: fn() -> Value,
    /// Ok, or why a value is refused (the error names the key).
    pub check: fn(&Value) -> Result<(), String>,
    pub meaning: &'static str,
}

impl Key {
    /// This key's value in `config`, as its type.
    pub fn read<T: serde::de::DeserializeOwned>(&self, config: &TrainConfig) -> T {
        config.declared(self.name)
    }
}

/// The checks declared keys share, each with the message a refused value gets.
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

/// Every key the registered methods and tasks declare.
pub fn declared_keys() -> Vec<Key> {
    let methods = crate::agent::entries().into_iter().flat_map(|m| m.keys);
    let envs = crate::env::registry().flat_map(|e| e.keys);
    methods.chain(envs).copied().collect()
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

fn declared_key(name: &str) -> Option<Key> {
    declared_keys().into_iter().find(|k| k.name == name)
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
    fn every_key_has_one_meaning() {
        let declared: Vec<Key> = declared_keys();
        let documented: Vec<&str> = KEY_DOCS
            .iter()
            .flat_map(|(keys, _)| keys.iter().copied())
            .chain(declared.iter().map(|k| k.name))
            .collect();
        let mut keys = TrainConfig::known_keys();
        keys.sort();
        let mut sorted: Vec<String> = documented.iter().map(|k| k.to_string()).collect();
        sorted.sort();
        sorted.dedup(); // a key two entries share is declared once and listed by both
        assert_eq!(
            sorted, keys,
            "KEY_DOCS and the declarations list each key once, and only keys"
        );
        assert!(KEY_DOCS.iter().all(|(_, meaning)| !meaning.is_empty()));
        assert!(declared.iter().all(|k| !k.meaning.is_empty()));
        for key in &declared {
            let fields = KEY_DOCS.iter().flat_map(|(keys, _)| keys.iter());
            assert!(
                fields.clone().all(|f| *f != key.name),
                "{} is a field and a declaration",
                key.name
            );
            assert_eq!(
                (key.check)(&(key.default)()),
                Ok(()),
                "{}'s default",
                key.name
            );
        }
    }
}
