//! Agents: the act / observe / update / diagnostics interface and the registry of methods.
//!
//! Agents act in [-1, 1]^act_dim; the trainer maps actions onto the env's own bounds.

mod noise;
mod savo;
mod savo_no_link;
mod td3;

pub use noise::Exploration;
pub use savo::Savo;

use crate::config::TrainConfig;
use crate::nn::Compute;
use crate::replay::Batch;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum AgentError {
    #[error("unknown method `{name}`; known methods: {known}")]
    Unknown { name: String, known: String },
    #[error("method `{method}`: {message}")]
    Invalid { method: String, message: String },
}

/// What an agent is built from.
pub struct AgentContext<'a> {
    pub config: &'a TrainConfig,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub compute: Compute,
    pub seed: u64,
}

pub trait Agent: Send {
    /// Actions for a row-major batch of observations; `noise_scale` multiplies the exploration
    /// noise (0 for evaluation).
    fn act(&mut self, obs: &[f32], noise_scale: f64) -> Vec<f32>;
    /// Which copies of the env just ended an episode (per-copy noise processes restart).
    fn observe(&mut self, done: &[bool]);
    /// One gradient update from a replay minibatch.
    fn update(&mut self, batch: &Batch);
    /// Scalars recorded at each evaluation (losses, Q values); a non-finite one means divergence.
    fn diagnostics(&mut self) -> Vec<(String, f64)>;
    /// Trainable parameters of every online network.
    fn param_count(&self) -> usize;
}

pub struct AgentEntry {
    pub name: &'static str,
    pub summary: &'static str,
    /// Method-specific checks of a resolved config.
    pub validate: fn(&TrainConfig) -> Result<(), String>,
    pub make: fn(AgentContext) -> Box<dyn Agent>,
}

/// Every method of the crate: a new method is one file plus one line here.
pub const REGISTRY: &[AgentEntry] = &[td3::ENTRY, savo::ENTRY, savo_no_link::ENTRY];

pub fn lookup(name: &str) -> Result<&'static AgentEntry, AgentError> {
    REGISTRY
        .iter()
        .find(|e| e.name == name)
        .ok_or_else(|| AgentError::Unknown {
            name: name.to_string(),
            known: names().join(", "),
        })
}

pub fn names() -> Vec<&'static str> {
    REGISTRY.iter().map(|e| e.name).collect()
}

/// Validates `config` for `method` and builds the agent.
pub fn make(method: &str, context: AgentContext) -> Result<Box<dyn Agent>, AgentError> {
    let entry = lookup(method)?;
    validate(entry, context.config)?;
    Ok((entry.make)(context))
}

pub fn validate(entry: &AgentEntry, config: &TrainConfig) -> Result<(), AgentError> {
    (entry.validate)(config).map_err(|message| AgentError::Invalid {
        method: entry.name.to_string(),
        message,
    })
}
