//! Agents: the act / observe / update / diagnostics interface and the crate's methods.
//!
//! Agents act in [-1, 1]^act_dim; the trainer maps actions onto the env's own bounds.

// The parts that several methods share; the methods themselves are declared by `methods!`.
mod candidates;
mod discrete;
mod noise;
mod selection;
mod stored;
mod td3_base;

/// Declares each method's module (a file or folder of `src/agent/` whose `ENTRY` is the
/// method) and lists the entries in [`REGISTRY`], in the order of their looks in figures.
macro_rules! methods {
    ($($method:ident,)*) => {
        $(mod $method;)*

        /// Every method of the crate.
        pub const REGISTRY: &[AgentEntry] = &[$($method::ENTRY),*];
    };
}

// Every method of the crate: a new method is one file plus one line here.
methods! {
    td3,
    savo,
    savo_no_link,
    savo_joint,
    ensemble,
    wolpertinger,
    td3_sampling,
    cem,
    greedy,
    greedy_td3,
}

pub(crate) use crate::streams::{Stream, stream};

pub use self::savo::Savo;
pub use noise::{EpsilonSchedule, Exploration};
pub use selection::ListTrace;

use crate::checkpoint::Persist;
use crate::config::{self, Checked, InitScheme, Key, TrainConfig};
use crate::env::ActionSet;
use crate::metrics::Writes;
use crate::nn::Compute;
use crate::registry::{Entry, Registry};
use crate::replay::Batch;
use std::sync::Arc;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum AgentError {
    #[error("unknown method `{name}`{hint}; known methods: {known}")]
    Unknown {
        name: String,
        /// A "did you mean" for the closest known method, or empty.
        hint: String,
        known: String,
    },
    #[error("method `{method}`: {}", refusal.message)]
    Invalid { method: String, refusal: Refusal },
}

impl AgentError {
    /// The hyperparameter at fault, where one is (sweep files point at its line).
    pub fn key(&self) -> Option<&'static str> {
        match self {
            Self::Invalid { refusal, .. } => refusal.key,
            Self::Unknown { .. } => None,
        }
    }
}

/// Why a method refuses a configuration: the key at fault, where one is, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub key: Option<&'static str>,
    pub message: String,
}

impl Refusal {
    pub fn of(key: &'static str, message: impl Into<String>) -> Self {
        Self {
            key: Some(key),
            message: message.into(),
        }
    }
}

/// What an agent is built from.
pub struct AgentContext<'a> {
    pub config: &'a Checked,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub compute: Compute,
    pub seed: u64,
    /// Discrete tasks: the items, which actions must be representations of.
    pub action_set: Option<Arc<ActionSet>>,
}

/// How `Agent::act` chooses: the rows of training explore and feed its metrics; evaluation's do
/// neither.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Acting {
    /// Training: exploration noise at this scale (the actor-noise schedule's value, which may
    /// reach 0) and every other exploration rule, such as SAVO's selection epsilon.
    Explore(f64),
    /// Evaluation: no noise, no epsilon, no metrics.
    Greedy,
}

impl Acting {
    /// The factor on the exploration noise: 0 for `Greedy`.
    pub fn noise_scale(self) -> f64 {
        match self {
            Self::Explore(scale) => scale,
            Self::Greedy => 0.0,
        }
    }

    pub fn exploring(self) -> bool {
        matches!(self, Self::Explore(_))
    }
}

/// `Persist` saves everything later acting and updates depend on: networks, targets, optimizer
/// states, generators, noise processes, counters and the metrics gathered since the last
/// evaluation (a checkpoint resumes bit for bit).
pub trait Agent: Send + Persist {
    /// Actions for a row-major batch of observations, exploring while training or greedy for
    /// evaluation.
    fn act(&mut self, obs: &[f32], acting: Acting) -> Vec<f32>;
    /// Floats per transition the agent keeps in replay beside it (SAVO: its proposals as made
    /// while acting, `Batch::extras` at update time); 0 for none.
    fn replay_extras(&self) -> usize {
        0
    }
    /// The extras of the rows of the last `act` call, row-major, moved out.
    fn take_extras(&mut self) -> Vec<f32> {
        Vec::new()
    }
    /// The extras of warm-up rows, whose `actions` (row-major) were drawn at random.
    fn warmup_extras(&mut self, _actions: &[f32]) -> Vec<f32> {
        Vec::new()
    }
    /// Which copies of the env just ended an episode (per-copy noise processes restart).
    fn observe(&mut self, done: &[bool]);
    /// One gradient update from a replay minibatch.
    fn update(&mut self, batch: &Batch);
    /// Scalars recorded at each evaluation (losses, Q values); a non-finite one means divergence.
    fn diagnostics(&mut self) -> Vec<(String, f64)>;
    /// Trainable parameters of every online network.
    fn param_count(&self) -> usize;
    /// Other noise-free acting rules to evaluate beside the agent's own (SAVO: `actor0`, the
    /// primary actor alone, the paper's Fig. 4b).
    fn eval_variants(&self) -> Vec<&'static str> {
        Vec::new()
    }
    /// Whether a noise-free `act` draws from the agent's generators (a sampling method's
    /// candidates on a continuous task): the evaluation then acts no more times than it did,
    /// running none of its other selection rules, so that training's draws stay as they were.
    fn greedy_acting_draws(&self) -> bool {
        false
    }
    /// After a noise-free `act`: the trace of its choice among its proposals, which the
    /// evaluation diagnoses per list index (the trainer's `list_eval`); `None` without a list.
    fn take_list_trace(&mut self) -> Option<ListTrace> {
        None
    }
    /// A noise-free action by variant `name` of `eval_variants`.
    fn act_variant(&mut self, obs: &[f32], _name: &str) -> Vec<f32> {
        self.act(obs, Acting::Greedy)
    }
    /// Q-landscape probes at one observation: each critic over a grid of the first two action
    /// dimensions (the first one alone for 1-D actions), the other dimensions held at a_0.
    fn q_landscape(&mut self, _obs: &[f32], _grid: usize) -> Vec<QProbe> {
        Vec::new()
    }
}

/// One critic's values over an action grid (SPEC section 4; the paper's Figs. 3, 10, 11).
#[derive(Debug, Clone, PartialEq)]
pub struct QProbe {
    /// `q0` for the primary critic's Q1, `q1`.. for the successive critics.
    pub critic: String,
    /// Grid points per axis, over [-1, 1]; `values` has grid^dims entries, row-major.
    pub grid: usize,
    pub dims: usize,
    pub values: Vec<f32>,
    /// For successive critic i: max_{j<i} Qbar(s, a_j), the baseline its pruned target keeps.
    pub baseline: Option<f32>,
    /// The list's proposals a_0..a_{K-1} at this state (whole actions, noise-free).
    pub proposals: Vec<Vec<f32>>,
}

/// The grid of a Q-landscape probe around `a0`: its first two coordinates (the first alone
/// for 1-D actions) swept over [-1, 1] in `grid` points each, the others held at a0. Returns
/// the swept dimensions and the grid's actions, row-major.
pub(crate) fn grid_around(a0: &[f32], grid: usize) -> (usize, Vec<f32>) {
    let dims = a0.len().min(2);
    let points = grid.pow(dims as u32);
    let axis = |i: usize| -1.0 + 2.0 * i as f32 / (grid - 1).max(1) as f32;
    let mut sweep = Vec::with_capacity(points * a0.len());
    for p in 0..points {
        let mut a = a0.to_vec();
        a[0] = axis(p / grid.pow(dims as u32 - 1));
        if dims == 2 {
            a[1] = axis(p % grid);
        }
        sweep.extend(a);
    }
    (dims, sweep)
}

#[derive(Clone, Copy)]
pub struct AgentEntry {
    pub name: &'static str,
    pub summary: &'static str,
    /// The method's page in the book, relative to `docs/` (`methods/NAME.md`), or empty: the
    /// generated registry page links it.
    pub docs: &'static str,
    /// Whether the method runs on discrete tasks (action sets) as well as continuous ones.
    pub discrete: bool,
    /// Whether the method builds its networks with the authors' options (`init`,
    /// `actor_final_norm`), as the methods on `savo/` do.
    pub authors_init: bool,
    /// The keys beyond the TD3 base that the method reads and shares with other methods,
    /// fields of `TrainConfig` among [`config::CLAIMABLE`] (K and the selection epsilon): job
    /// keys hash, and the report labels a job by, the keys its method and task read.
    pub shared_keys: &'static [&'static str],
    /// The method's own keys, declared in its file (or a file it shares them with) as typed
    /// parameters (`config::params!`, whose `KEYS` these are) and read as them.
    pub keys: &'static [&'static [Key]],
    /// The metrics the method writes (grouped by the part of it that writes them, as
    /// `Exploration::METRICS`): the metric reference's "written by" column comes from these,
    /// and a test checks every method's stored metrics against them.
    pub metrics: &'static [&'static [Writes]],
    /// Method-specific checks of a resolved config, for a discrete task or a continuous one.
    pub validate: fn(&TrainConfig, bool) -> Result<(), Refusal>,
    pub make: fn(AgentContext) -> Box<dyn Agent>,
}

impl AgentEntry {
    /// The keys the method reads beyond the TD3 base: its `shared_keys` and its declared `keys`.
    pub fn key_names(&self) -> Vec<&'static str> {
        let declared = self.declared().map(|k| k.name);
        self.shared_keys.iter().copied().chain(declared).collect()
    }

    /// The declarations of the method's own keys.
    pub fn declared(&self) -> impl Iterator<Item = Key> + '_ {
        self.keys.iter().flat_map(|group| group.iter().copied())
    }
}

/// The paper's method, whose lead over the others a report tests by default (`report
/// --claimant`).
pub const PAPER_CLAIMANT: &str = savo::ENTRY.name;
/// The baseline a report sets every group against by default (`report --reference`).
pub const PAPER_REFERENCE: &str = td3::ENTRY.name;

impl Entry for AgentEntry {
    const KIND: &'static str = "method";

    fn name(&self) -> &'static str {
        self.name
    }

    fn declared(&self) -> impl Iterator<Item = Key> + '_ {
        AgentEntry::declared(self)
    }
}

/// Validates `config` for `entry` and builds the agent (`methods`: the catalog's, which the
/// refusal of the authors' options names).
pub fn make(
    entry: &AgentEntry,
    context: AgentContext,
    methods: &Registry<AgentEntry>,
) -> Result<Box<dyn Agent>, AgentError> {
    validate(entry, context.config, context.action_set.is_some(), methods)?;
    Ok((entry.make)(context))
}

/// Checks that `entry` runs on this kind of task with `config`.
pub fn validate(
    entry: &AgentEntry,
    config: &TrainConfig,
    discrete: bool,
    methods: &Registry<AgentEntry>,
) -> Result<(), AgentError> {
    let authors = config.init != InitScheme::Pytorch || config.actor_final_norm;
    let supported = if discrete && !entry.discrete {
        Err(Refusal {
            key: None,
            message: "runs on continuous tasks only, and this task has a discrete action set"
                .into(),
        })
    } else if authors && !entry.authors_init {
        let key = if config.init != InitScheme::Pytorch {
            "init"
        } else {
            "actor_final_norm"
        };
        Err(Refusal::of(
            key,
            format!(
                "`init = \"orthogonal\"` and `actor_final_norm` are implemented for {} only",
                methods
                    .iter()
                    .filter(|e| e.authors_init)
                    .map(|e| e.name)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ))
    } else {
        Ok(())
    };
    let declared = entry.declared().collect::<Vec<_>>();
    supported
        .and_then(|()| {
            config::check_declared(config, &declared).map_err(|e| Refusal {
                key: entry.declared().map(|k| k.name).find(|k| *k == e.key()),
                message: e.to_string(),
            })
        })
        .and_then(|()| (entry.validate)(config, discrete))
        .map_err(|refusal| AgentError::Invalid {
            method: entry.name.to_string(),
            refusal,
        })
}
