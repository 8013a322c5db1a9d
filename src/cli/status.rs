//! `status` and `show`: what a database holds, by job status or one job at a time.

use super::*;

#[derive(clap::Args)]
pub(super) struct StatusArgs {
    /// Counts and failures as one JSON object.
    #[arg(long)]
    pub(super) json: bool,
    /// Only this sweep's jobs.
    #[arg(long)]
    pub(super) sweep: Option<String>,
}

pub(super) fn status_command(args: StatusArgs, db: Db) -> Result<ExitCode> {
    let StatusArgs { json, sweep } = args;
    status(&db.db, sweep.as_deref(), json)
}

#[derive(clap::Args)]
pub(super) struct ShowArgs {
    key: String,
}

pub(super) fn show_command(args: ShowArgs, db: Db) -> Result<ExitCode> {
    let ShowArgs { key } = args;
    show(&db.db, &key)
}

pub(super) fn status(db: &Path, sweep: Option<&str>, json: bool) -> Result<ExitCode> {
    if !db.exists() {
        bail!("no database at {}", db.display());
    }
    let store = Store::open(db)?;
    let counts = store.summary(sweep)?;
    let failures = store.failures(sweep)?;
    let running = store.running(sweep)?;
    let total: i64 = counts.iter().map(|(_, n)| n).sum();
    // The env step each running job would resume from, were its run to die now.
    let checkpoints = crate::checkpoint::dir_of(db);
    // Pending jobs that the next run resumes rather than starts.
    let resumable = {
        let keys = crate::checkpoint::keys_in(&checkpoints);
        let statuses = store.statuses(&keys)?;
        keys.iter()
            .filter(|k| statuses.get(*k) == Some(&crate::store::Status::Pending))
            .count()
    };
    let saved_at = |key: &str| {
        crate::checkpoint::Checkpoint::step_of(&crate::checkpoint::path_of(&checkpoints, key), key)
            .ok()
            .flatten()
    };
    if json {
        let row = serde_json::json!({
            "database": db.display().to_string(),
            "sweep": sweep,
            "total": total,
            "counts": counts.iter().cloned().collect::<std::collections::BTreeMap<String, i64>>(),
            "pending_with_checkpoint": resumable,
            "running": running.iter().map(|job| {
                let mut row = serde_json::to_value(job).expect("serializes");
                row["eta_seconds"] = serde_json::json!(job.eta_seconds());
                row["holder_gone"] = serde_json::json!(crate::sweep::holder::gone(&job.worker));
                row["checkpoint_step"] = serde_json::json!(saved_at(&job.job_key));
                row
            }).collect::<Vec<_>>(),
            "failed": failures.iter().map(|(key, method, env, error)| serde_json::json!({
                "job_key": key, "method": method, "env": env, "error": error,
            })).collect::<Vec<_>>(),
        });
        println!("{row}");
    } else {
        println!("{}: {total} job(s)", db.display());
        for (status, n) in &counts {
            println!("  {status:<8} {n}");
        }
        if resumable > 0 {
            println!("  {resumable} pending job(s) resume from their checkpoints");
        }
        for job in &running {
            let eta = match crate::sweep::holder::gone(&job.worker) {
                Some(why) => format!("holder gone ({why}): the next run claims it at once"),
                None => job
                    .eta_seconds()
                    .map_or("eta -".into(), |s| format!("eta {}", clock(s))),
            };
            let beat = job
                .heartbeat_age_seconds
                .map_or(String::new(), |s| format!(", heartbeat {s:.0}s ago"));
            let saved = saved_at(&job.job_key)
                .map_or(String::new(), |s| format!(", checkpoint at step {s}"));
            println!(
                "  running {} {} {} seed {}: step {}/{} ({:.0}%), {} elapsed, {eta}{beat}{saved} ({})",
                job.job_key,
                job.method,
                job.env,
                job.seed,
                job.step,
                job.total_steps,
                100.0 * job.step as f64 / job.total_steps.max(1) as f64,
                clock(job.elapsed_seconds),
                job.worker
            );
        }
        for (key, method, env, error) in &failures {
            println!("  failed {key} ({method} on {env}): {error}");
        }
    }
    Ok(if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

pub(super) fn show(db: &Path, key: &str) -> Result<ExitCode> {
    if !db.exists() {
        bail!("no database at {}", db.display());
    }
    let store = Store::open(db)?;
    let Some(job) = store.job(key)? else {
        bail!(
            "no job `{key}` in {} (savo-sweep list SPEC shows keys)",
            db.display()
        )
    };
    println!(
        "job {key}: {} on {}, seed {}, {} (attempts: {}, {:.1} s)",
        job.method,
        job.env,
        job.seed,
        job.status.as_str(),
        job.attempts,
        job.wall_seconds
    );
    if let Some(worker) = job.worker.filter(|w| !w.is_empty()) {
        println!("worker: {worker}");
    }
    if let Some(error) = job.error.filter(|e| !e.is_empty()) {
        println!("error: {error}");
    }
    println!("config: {}", job.config);
    print_curve(db, key)?;
    Ok(ExitCode::SUCCESS)
}

pub(super) fn print_curve(db: &Path, key: &str) -> Result<()> {
    let store = Store::open(db)?;
    println!("{:>10}  {:>12}  {:>10}", "step", "return", "std");
    for e in store.evals(key)? {
        println!(
            "{:>10}  {:>12.2}  {:>10.2}",
            e.step, e.return_mean, e.return_std
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_database_or_job_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("r.sqlite");
        let err = show(&db, "abc").unwrap_err().to_string();
        assert!(
            err.contains("no database") && err.contains("r.sqlite"),
            "{err}"
        );
        Store::open(&db).unwrap();
        let err = show(&db, "abc").unwrap_err().to_string();
        assert!(err.contains("abc"), "{err}");
        assert_eq!(status(&db, None, true).unwrap(), ExitCode::SUCCESS);
    }
}
