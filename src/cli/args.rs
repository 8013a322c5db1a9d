//! The argument groups that several commands share: the database, which jobs of a sweep file,
//! how they run and how a report looks.

use crate::agent::{PAPER_CLAIMANT, PAPER_REFERENCE};
use crate::catalog::Catalog;
use crate::config::parse_cli_value;
use crate::nn::DeviceKind;
use crate::report::formats::{Copies, Format};
use crate::report::{Band, ReportOptions, Roles};
use crate::store::DEFAULT_DB;
use crate::sweep::{self, Shard};
use anyhow::{Result, bail};
use serde_json::Map;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(clap::Args, Clone)]
pub(super) struct DbArg {
    /// Result database (SQLite), for every command.
    #[arg(long, global = true, env = "SAVO_DB", hide_env_values = true, default_value = DEFAULT_DB)]
    pub(super) db: PathBuf,
}

/// What every command runs against: the result database and the program's catalog.
#[derive(Clone)]
pub(super) struct Db {
    pub(super) db: PathBuf,
    pub(super) catalog: Arc<Catalog>,
}

/// Which jobs of a sweep file, and with what over them.
#[derive(clap::Args, Clone)]
pub(super) struct Select {
    /// Only jobs matching every KEY=VALUE (method, env, seed or any hyperparameter), e.g.
    /// --filter method=savo,env=mine.
    #[arg(long, value_name = "KEY=VALUE,..")]
    pub(super) filter: Option<String>,
    /// A hyperparameter over every job, repeatable: --set total_steps=1000.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub(super) set: Vec<String>,
    /// Only shard I of N (every N-th job from the I-th, after --filter), as a Slurm array
    /// task runs it: --shard 0/4.
    #[arg(long, value_name = "I/N")]
    pub(super) shard: Option<Shard>,
}

impl Select {
    pub(super) fn load(&self, catalog: &Arc<Catalog>, spec: &Path) -> Result<sweep::Sweep> {
        let mut sweep = sweep::load(catalog, spec)?.with_overrides(&pairs(&self.set)?)?;
        for w in &sweep.warnings {
            tracing::warn!("{w}");
        }
        if let Some(filter) = &self.filter {
            let items: Vec<String> = filter.split(',').map(str::to_string).collect();
            let filter: Vec<(String, serde_json::Value)> = pairs(&items)?.into_iter().collect();
            sweep = sweep.filtered(&filter)?;
        }
        Ok(match self.shard {
            Some(shard) => sweep.sharded(shard),
            None => sweep,
        })
    }

    /// The same selection as `run` arguments, shard aside (for the Slurm tasks).
    pub(super) fn run_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(filter) = &self.filter {
            args.extend(["--filter".to_string(), filter.clone()]);
        }
        for set in &self.set {
            args.extend(["--set".to_string(), set.clone()]);
        }
        args
    }
}

/// KEY=VALUE items as a map, values parsed as JSON where they parse.
pub(super) fn pairs(items: &[String]) -> Result<Map<String, serde_json::Value>> {
    let mut map = Map::new();
    for item in items {
        let Some((key, value)) = item.split_once('=') else {
            bail!("`{item}`: expected KEY=VALUE");
        };
        map.insert(key.trim().to_string(), parse_cli_value(value.trim()));
    }
    Ok(map)
}

#[derive(clap::Args, Clone)]
pub(super) struct Exec {
    /// Jobs run at once, each on one thread [default: one per core].
    #[arg(long)]
    pub(super) jobs: Option<usize>,
    /// Compute backend for the networks.
    #[arg(long, value_enum, default_value_t = DeviceKind::Flex)]
    pub(super) device: DeviceKind,
    /// No progress bar.
    #[arg(long)]
    pub(super) quiet: bool,
    /// Seconds after which a running job whose run stopped renewing its heartbeat is taken
    /// over by another run (several runs may work on one database).
    #[arg(long, value_name = "SECONDS", default_value_t = sweep::runner::DEFAULT_LEASE_SECONDS)]
    pub(super) lease: f64,
    /// Each running job saves a checkpoint every this many env steps (beside the database, in
    /// DB.checkpoints/); a job claimed again resumes from it. Jobs also checkpoint when
    /// stopped by Ctrl-C or SIGTERM.
    #[arg(long, value_name = "STEPS")]
    pub(super) checkpoint_every: Option<u64>,
    /// ... and every this many minutes of a job's wall time; 0 turns the timed ones off.
    #[arg(long, value_name = "MINUTES", default_value_t = 10.0)]
    pub(super) checkpoint_minutes: f64,
    /// Keep the checkpoints of done jobs (removed by default).
    #[arg(long)]
    pub(super) keep_checkpoints: bool,
}

#[derive(clap::Args, Clone)]
pub(super) struct Look {
    /// The band around mean curves.
    #[arg(long, value_enum, default_value_t = Band::Ci)]
    pub(super) band: Band,
    /// Bootstrap the statistics with rliable's own index stream (NumPy's MT19937 seeded 42),
    /// reproducing its confidence intervals; the default draws from the crate's generator.
    #[arg(long)]
    pub(super) rliable_exact: bool,
    /// The figures' formats, comma-separated: SVG is always written (index.html shows it),
    /// PNG (at twice the size) and PDF (vector, fonts embedded) are copies of it.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "svg")]
    pub(super) format: Vec<Format>,
    /// The method whose lead over each other method the verdicts and the probabilities of
    /// improvement test.
    #[arg(long, value_name = "METHOD", default_value = PAPER_CLAIMANT)]
    pub(super) claimant: String,
    /// The baseline of the final-returns table's `vs` column.
    #[arg(long, value_name = "METHOD", default_value = PAPER_REFERENCE)]
    pub(super) reference: String,
}

impl Look {
    /// The options, once `--claimant` and `--reference` name methods of `catalog`.
    pub(super) fn options(&self, catalog: &Catalog) -> Result<ReportOptions> {
        Ok(ReportOptions {
            band: self.band,
            rliable_exact: self.rliable_exact,
            copies: Copies::of(&self.format),
            roles: Roles {
                claimant: method_name(catalog, "--claimant", &self.claimant)?,
                reference: method_name(catalog, "--reference", &self.reference)?,
            },
        })
    }
}

/// A method of `catalog` given as `flag`, or an error that lists them.
pub(super) fn method_name(catalog: &Catalog, flag: &str, name: &str) -> Result<String> {
    match catalog.method(name) {
        Ok(entry) => Ok(entry.name.to_string()),
        Err(e) => bail!("{flag}: {e}"),
    }
}
