//! `slurm` and `merge`: job arrays for a cluster, and joining their shard databases.

use super::{Db, Select};
use crate::store::Store;
use crate::sweep::slurm::{self as cluster, SlurmOptions};
use anyhow::{Result, bail};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub(super) struct SlurmArgs {
    pub(super) spec: PathBuf,
    #[command(flatten)]
    pub(super) select: Select,
    /// Array tasks (shards) [default: one per job, at most 64].
    #[arg(long)]
    pub(super) array: Option<usize>,
    #[arg(long)]
    pub(super) partition: Option<String>,
    /// Time limit per task (Slurm's format, e.g. 12:00:00); jobs stop cleanly 2 minutes
    /// before it and resume when the array is submitted again.
    #[arg(long)]
    pub(super) time: Option<String>,
    /// Cores per task: each task runs this many jobs at once.
    #[arg(long, default_value_t = 1)]
    pub(super) cpus_per_task: usize,
    /// Memory per task (Slurm's format, e.g. 8G).
    #[arg(long)]
    pub(super) mem: Option<String>,
    /// Folder of the shards' databases and the tasks' logs.
    #[arg(long, default_value = "results/shards")]
    pub(super) shards: PathBuf,
    /// Where the merge job renders the figures.
    #[arg(long, default_value = "figures")]
    pub(super) report: PathBuf,
    /// Where the scripts go [default: the shards folder].
    #[arg(long)]
    pub(super) scripts: Option<PathBuf>,
    /// Submit the array and the merge job with sbatch.
    #[arg(long)]
    pub(super) submit: bool,
    /// With --submit: return only once the merge job has run.
    #[arg(long, requires = "submit")]
    pub(super) wait: bool,
}

pub(super) fn slurm_command(args: SlurmArgs, db: Db) -> Result<ExitCode> {
    let SlurmArgs {
        spec,
        select,
        array,
        partition,
        time,
        cpus_per_task,
        mem,
        shards,
        report,
        scripts,
        submit,
        wait,
    } = args;
    let sweep = select.load(&db.catalog, &spec)?;
    if select.shard.is_some() {
        bail!("--shard is for `run`: each array task gets its own");
    }
    let array = array.unwrap_or(sweep.jobs.len().clamp(1, 64));
    if array == 0 || cpus_per_task == 0 {
        bail!("--array and --cpus-per-task must be at least 1");
    }
    let workdir = std::env::current_dir()?;
    let options = SlurmOptions {
        array,
        partition,
        time,
        cpus_per_task,
        mem,
        shards: shards.clone(),
        into: db.db.clone(),
        report: Some(report),
        run_args: select.run_args(),
    };
    let text = cluster::scripts(
        &spec,
        &sweep.name,
        &options,
        &std::env::current_exe()?,
        &workdir,
    );
    if let Some(warning) = cluster::portability_warning(&cluster::cpu_specific_features()) {
        eprintln!("{warning}");
    }
    let folder = scripts.unwrap_or(shards);
    let (array_script, merge_script) = cluster::write(&text, &sweep.name, &options, &folder)?;
    println!(
        "{}: {} job(s) in {array} array task(s); wrote {} and {}",
        sweep.name,
        sweep.jobs.len(),
        array_script.display(),
        merge_script.display()
    );
    if submit {
        let (array_id, merge_id) = cluster::submit(&array_script, &merge_script, wait)?;
        println!("submitted array {array_id} and merge {merge_id} (after the array)");
    } else {
        println!(
            "submit: sbatch {} && sbatch --dependency=afterany:<array id> {}",
            array_script.display(),
            merge_script.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub(super) struct MergeArgs {
    #[arg(required = true)]
    pub(super) shards: Vec<PathBuf>,
    /// The database merged into [default: --db].
    #[arg(long)]
    pub(super) into: Option<PathBuf>,
}

pub(super) fn merge_command(args: MergeArgs, db: Db) -> Result<ExitCode> {
    let MergeArgs { shards, into } = args;
    let into = into.unwrap_or(db.db);
    let mut store = Store::open(&into, &db.catalog)?;
    // A shard whose task never started is named at the end; the others still merge.
    let (present, missing): (Vec<&PathBuf>, Vec<&PathBuf>) =
        shards.iter().partition(|s| s.exists());
    for shard in present {
        let r = store.merge(shard)?;
        println!(
            "{}: {} job(s): {} done, {} failed, {} pending copied; {} unchanged",
            shard.display(),
            r.jobs,
            r.done,
            r.failed,
            r.pending,
            r.unchanged
        );
    }
    println!(
        "merged {} shard(s) into {}",
        shards.len() - missing.len(),
        into.display()
    );
    if !missing.is_empty() {
        let names: Vec<String> = missing.iter().map(|m| m.display().to_string()).collect();
        bail!("no database at {}", names.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use crate::cli::Cli;
    use clap::Parser;

    #[test]
    fn wait_needs_submit_and_an_empty_array_is_refused() {
        let parse = |args: &[&str]| Cli::try_parse_from([&["savo-sweep", "slurm"], args].concat());
        assert!(
            parse(&["s.toml", "--wait"]).is_err(),
            "--wait without --submit"
        );
        let dir = tempfile::tempdir().unwrap();
        let spec = dir.path().join("s.toml");
        std::fs::write(
            &spec,
            "[sweep]\nname = \"s\"\nmethods = [\"td3\"]\nenvs = [\"pendulum\"]\nseeds = 1\n",
        )
        .unwrap();
        let cli = parse(&[spec.to_str().unwrap(), "--array", "0"]).unwrap();
        let err = super::super::dispatch(cli, crate::catalog::Catalog::builtin())
            .unwrap_err()
            .to_string();
        assert!(err.contains("--array"), "{err}");
    }
}
