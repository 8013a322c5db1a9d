//! Sweeps: TOML grids expanded to jobs ([`spec`]) and run in a rayon pool into the store
//! ([`runner`]); [`cost`] prices them on this machine beforehand; [`slurm`] runs them as
//! Slurm job arrays, one shard per task; [`holder`] tells whether the run holding a job is gone; [`status`] reports what a
//! database holds.

pub mod cost;
pub mod holder;
pub mod runner;
pub mod slurm;
pub mod spec;
pub mod status;

pub use runner::{RunOptions, RunReport, run_jobs, run_sweep};
pub use spec::{Shard, SpecError, Sweep, load, parse};
