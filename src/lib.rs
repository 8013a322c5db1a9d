//! savo: a reproduction of SAVO (Successive Actors for Value Optimization) built as an
//! experiment-sweep orchestrator with a SQLite result database.
//!
//! Layers, bottom up: [`env`](mod@env) (vectorized tasks) and [`nn`] (burn building blocks)
//! feed the [`agent`] methods; [`catalog::Catalog`] holds the methods and tasks of a program,
//! built once and handed down; [`train`] runs one job; [`sweep`] expands TOML grids and runs
//! jobs in a rayon pool into the [`store`]; [`report`] turns the store into SVG figures;
//! [`cli`] is the command line. The benchmarks are a program of their own, `savo-bench`.

pub mod agent;
pub mod catalog;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod env;
pub mod list_eval;
pub mod memory;
pub mod metrics;
pub mod nn;
pub mod registry;
pub mod replay;
pub mod report;
pub mod store;
pub mod streams;
pub mod suggest;
pub mod sweep;
pub mod train;
