//! Sweeps: TOML grids expanded to jobs ([`spec`]) and run in a rayon pool into the store
//! ([`runner`]); [`cost`] prices them on this machine beforehand.

pub mod cost;
pub mod runner;
pub mod spec;

pub use runner::{RunOptions, RunReport, run_jobs, run_sweep};
pub use spec::{SpecError, Sweep, load, parse};
