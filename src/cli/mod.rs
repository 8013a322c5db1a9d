//! `savo-sweep`, the command line, as a library function: the binary calls [`main`], and a
//! program that adds its own methods or tasks builds its catalog with them
//! (`Catalog::builder().method(M).task(T).build()`) and calls [`main_with`] to get the whole
//! command line with them in it (CONTRIBUTING.md).

mod args;
mod catalog;
mod command;
mod dispatch;
mod list;
mod report;
mod run;
mod slurm;
mod status;

pub use catalog::{BookRegion, book_regions, reference_pages};
pub use dispatch::{main, main_with, run_args};
pub use run::LEFT_TO_OTHERS;

use args::{Db, DbArg, Exec, Look, Select, method_name, pairs};
#[cfg(test)]
use {command::Cli, dispatch::dispatch};
