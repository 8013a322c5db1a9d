//! Runs jobs N at a time in a rayon pool, each on one thread, writing through one writer.
//!
//! Jobs never touch the database: they send records over a channel to a single writer thread
//! that commits them in batched transactions, so parallel jobs cannot meet "database is
//! locked". A job that panics or diverges is stored as failed with its message; the rest go on.
//!
//! Several runs (processes, machines on one file system's database) may work on one sweep:
//! each job is claimed atomically before it starts, the writer renews the heartbeat of this
//! run's jobs (with the env step each has reached), and a job whose heartbeat is older than the
//! lease (its run died) is claimed again by the next run that reaches it; so is, at once, a job
//! whose run was on this host and is gone ([`holder::gone`]). A live job is never taken, nor
//! its rows deleted. A run whose writes fail (a full disk) stops its jobs and gives them back.
//!
//! Jobs save checkpoints beside the database (`checkpoint::dir_of`) on the schedule of
//! [`CheckpointPolicy`] and when they stop on request. The writer moves a checkpoint into place
//! only after the results it covers are committed, so a job claimed again resumes from its
//! checkpoint and keeps the rows up to its step: the claim deletes only those after it.

use crate::agent::QProbe;
use crate::catalog::Catalog;
use crate::checkpoint::{self, Checkpoint, CheckpointError};
use crate::memory::JobMemory;
use crate::nn::DeviceKind;
use crate::store::{Claim, Outcome, PeakMemory, Status, Store, StoreError};
use crate::train::{EvalRecord, JobSpec, Recorder, Trained, WriteBody, train};
use anyhow::Result;
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::{Sweep, holder};

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub db: PathBuf,
    /// Jobs run at once (each single-threaded).
    pub jobs: usize,
    pub device: DeviceKind,
    pub progress: bool,
    /// A running job whose heartbeat is older than this (seconds) belongs to a dead run and is
    /// claimed again.
    pub lease_seconds: f64,
    /// Set (by a signal handler, say) to stop: no job starts any more, running jobs save a
    /// checkpoint, end `interrupted` and go back to pending.
    pub stop: Arc<AtomicBool>,
    pub checkpoints: CheckpointPolicy,
}

/// When running jobs save checkpoints, besides when they stop on request.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointPolicy {
    /// Every this many env steps.
    pub every_steps: Option<u64>,
    /// Every this many minutes of a job's wall time.
    pub every_minutes: Option<f64>,
    /// Keep the checkpoints of done jobs (removed by default; failed jobs' always are, so that
    /// their next attempt starts afresh).
    pub keep: bool,
}

impl Default for CheckpointPolicy {
    /// Every 10 minutes: a paper job loses at most that much to a kill.
    fn default() -> Self {
        Self {
            every_steps: None,
            every_minutes: Some(10.0),
            keep: false,
        }
    }
}

impl RunOptions {
    /// One job at a time on the CPU into `db`, no progress bars, the default lease.
    pub fn new(db: &Path) -> Self {
        Self {
            db: db.to_path_buf(),
            jobs: 1,
            device: DeviceKind::Flex,
            progress: false,
            lease_seconds: DEFAULT_LEASE_SECONDS,
            stop: Arc::default(),
            checkpoints: CheckpointPolicy::default(),
        }
    }
}

/// The default lease: heartbeats come every lease / 4.
pub const DEFAULT_LEASE_SECONDS: f64 = 300.0;

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunReport {
    pub total: usize,
    /// Jobs already done before this run.
    pub skipped: usize,
    pub done: usize,
    /// (job key, error) of the jobs that failed in this run.
    pub failed: Vec<(String, String)>,
    /// Jobs another live run was running: left to it.
    pub elsewhere: usize,
    /// The most seconds left of those jobs' leases, were their run to have died.
    pub elsewhere_lease_left: Option<f64>,
    /// Jobs stopped on request while running, and jobs not started because of it.
    pub interrupted: usize,
    pub not_started: usize,
    /// Jobs that resumed from a checkpoint.
    pub resumed: usize,
}

enum Msg {
    Eval {
        key: String,
        record: EvalRecord,
    },
    Probe {
        key: String,
        step: u64,
        obs: Vec<f32>,
        probe: QProbe,
    },
    /// A checkpoint written to `temporary`, to be renamed onto `path` once the results sent
    /// before it are committed.
    Checkpoint {
        key: String,
        temporary: PathBuf,
        path: PathBuf,
    },
    Finish {
        key: String,
        outcome: Outcome,
        memory: PeakMemory,
    },
}

/// The env step each running job of this run has reached, for the heartbeats.
type LiveSteps = Arc<Mutex<Vec<(String, Arc<AtomicU64>)>>>;

struct ChannelRecorder<'a> {
    key: &'a str,
    tx: &'a Sender<Msg>,
    /// This job's entry of the run's `LiveSteps`.
    live: Arc<AtomicU64>,
    /// Set when the writer failed: jobs stop as on a stop request.
    writer_failed: &'a AtomicBool,
    /// The job's own bar: env steps done at each evaluation, its rate and ETA.
    bar: &'a ProgressBar,
    stop: &'a AtomicBool,
    policy: &'a CheckpointPolicy,
    /// The job's checkpoint file.
    path: PathBuf,
    resume: Option<Checkpoint>,
    /// The step and time of the last checkpoint (or of the start).
    last: (u64, Instant),
}

impl Recorder for ChannelRecorder<'_> {
    fn eval(&mut self, record: EvalRecord) {
        self.bar.set_position(record.step);
        self.bar
            .set_message(format!("return {:.1}", record.return_mean));
        let _ = self.tx.send(Msg::Eval {
            key: self.key.to_string(),
            record,
        });
    }

    fn probe(&mut self, step: u64, obs: &[f32], probe: QProbe) {
        let _ = self.tx.send(Msg::Probe {
            key: self.key.to_string(),
            step,
            obs: obs.to_vec(),
            probe,
        });
    }

    fn progress(&mut self, step: u64) {
        self.live.store(step, Ordering::Relaxed);
    }

    fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || self.writer_failed.load(Ordering::Relaxed)
    }

    fn resume(&mut self) -> Option<Checkpoint> {
        self.resume.take()
    }

    fn checkpoint_due(&mut self, step: u64, stopping: bool) -> bool {
        let (last_step, last_time) = self.last;
        // Nothing is new since the last checkpoint (or the start).
        if step <= last_step {
            return false;
        }
        stopping
            || self
                .policy
                .every_steps
                .is_some_and(|n| step >= last_step + n)
            || self
                .policy
                .every_minutes
                .is_some_and(|m| last_time.elapsed().as_secs_f64() >= m * 60.0)
    }

    fn save_checkpoint(&mut self, step: u64, write: &mut WriteBody) -> Result<(), CheckpointError> {
        // Tried again at the next interval, not at every step, when it fails.
        self.last = (step, Instant::now());
        let temporary = Checkpoint::write_temporary(&self.path, self.key, step, write)?;
        let _ = self.tx.send(Msg::Checkpoint {
            key: self.key.to_string(),
            temporary,
            path: self.path.clone(),
        });
        Ok(())
    }
}

/// Runs every job of `sweep` not already done.
pub fn run_sweep(sweep: &Sweep, options: &RunOptions) -> Result<RunReport> {
    Store::open(&options.db, &sweep.catalog)?.record_sweep(
        &sweep.name,
        sweep.description.as_deref(),
        &sweep.file,
        &sweep.text,
    )?;
    let device = options.device;
    run_jobs(
        &sweep.catalog,
        &sweep.name,
        &sweep.jobs,
        options,
        move |job, recorder| Ok(train(job, device, recorder)?),
    )
}

/// Runs every job of `jobs` not already done in the database, with `execute` doing the work
/// (the trainer, or a stand-in in tests).
pub fn run_jobs<F>(
    catalog: &Arc<Catalog>,
    sweep: &str,
    jobs: &[JobSpec],
    options: &RunOptions,
    execute: F,
) -> Result<RunReport>
where
    F: Fn(&JobSpec, &mut dyn Recorder) -> Result<Trained> + Sync,
{
    let mut store = Store::open(&options.db, catalog)?;
    store.register(sweep, jobs)?;
    let keys: Vec<String> = jobs.iter().map(JobSpec::key).collect();
    let todo = to_run(&mut store, jobs, &keys, options)?;
    let mut report = RunReport {
        total: jobs.len(),
        skipped: jobs.len() - todo.len(),
        ..RunReport::default()
    };
    if todo.is_empty() {
        return Ok(report);
    }
    tracing::info!(
        "{}: {} job(s) to run, {} already done, {} at a time on {}",
        sweep,
        todo.len(),
        report.skipped,
        options.jobs,
        options.device
    );
    let claim = Claim {
        worker: holder::this_run(),
        device: options.device.numeric_path(),
        git_commit: git_commit(),
    };
    let (tx, rx) = channel::<Msg>();
    let run = JobRun {
        options,
        claim: &claim,
        checkpoints: checkpoint::dir_of(&options.db),
        claims: Mutex::new(Store::open(&options.db, catalog)?),
        tx,
        live: LiveSteps::default(),
        writer_failed: Arc::default(),
        bars: Bars::new(options.progress, todo.len()),
        execute: &execute,
    };
    let writer = {
        let (live, failed) = (run.live.clone(), run.writer_failed.clone());
        let (worker, dir, keep) = (
            claim.worker.clone(),
            run.checkpoints.clone(),
            options.checkpoints.keep,
        );
        let beat = Duration::from_secs_f64(options.lease_seconds / 4.0);
        std::thread::spawn(move || {
            let written = write_all(store, rx, &worker, beat, &dir, keep, &live);
            failed.store(written.is_err(), Ordering::Relaxed);
            written
        })
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.jobs.max(1))
        .thread_name(|i| format!("savo-job-{i}"))
        .build()?;
    let outcomes: Result<Vec<(String, Ended)>> = pool.install(|| {
        // Claimed in `todo`'s order, each by the next free thread (`par_bridge` pulls items one at
        // a time); the outcomes are put back in that order below.
        let ended: Result<Vec<(usize, (String, Ended))>> = todo
            .iter()
            .enumerate()
            .par_bridge()
            .map(|(i, (job, key))| Ok((i, (key.to_string(), run.one(job, key)?))))
            .collect();
        let mut ended = ended?;
        ended.sort_by_key(|(i, _)| *i);
        Ok(ended.into_iter().map(|(_, outcome)| outcome).collect())
    });
    run.bars.total.finish_and_clear();
    // The writer ends when the last sender is gone.
    drop(run);
    let written = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the database writer panicked"))?;
    if let Err(e) = written {
        return Err(give_back(
            (&options.db, catalog),
            &claim.worker,
            e.into(),
            options.lease_seconds,
        ));
    }
    // A claim that could not be written (the writer itself may have had nothing to write).
    let outcomes = outcomes.map_err(|e| {
        give_back(
            (&options.db, catalog),
            &claim.worker,
            e,
            options.lease_seconds,
        )
    })?;
    report.elsewhere_lease_left = lease_left(catalog, options, &outcomes)?;
    report.count(outcomes);
    Ok(report)
}

/// The jobs of `jobs` (with their `keys`) that are not done, in the order to run them; failed
/// ones are reset for another attempt and those a gone run of this host held are freed.
fn to_run<'j>(
    store: &mut Store,
    jobs: &'j [JobSpec],
    keys: &'j [String],
    options: &RunOptions,
) -> Result<Vec<(&'j JobSpec, &'j String)>> {
    let statuses = store.statuses(keys)?;
    let checkpoints = checkpoint::dir_of(&options.db);
    let todo: Vec<(&JobSpec, &String)> = jobs
        .iter()
        .zip(keys)
        .filter(|(_, k)| statuses.get(*k) != Some(&Status::Done))
        .collect();
    // Jobs with checkpoints first, the furthest along first: a run cut short (a session's end,
    // a wall-clock limit) finishes what it started before it starts anything new.
    let steps: Vec<Option<u64>> = todo
        .iter()
        .map(|(_, key)| {
            let path = checkpoint::path_of(&checkpoints, key);
            Checkpoint::step_of(&path, key).ok().flatten()
        })
        .collect();
    let todo: Vec<(&JobSpec, &String)> =
        resume_first(&steps).into_iter().map(|i| todo[i]).collect();
    // Failed jobs run again; each run gives them one attempt.
    let failed: Vec<String> = todo
        .iter()
        .filter(|(_, k)| statuses.get(*k) == Some(&Status::Failed))
        .map(|(_, k)| k.to_string())
        .collect();
    store.retry_failed(&failed)?;
    let reclaimed = claim_from_gone_holders(store, &todo)?;
    // Those a gone run held were just reported (and freed); the rest are another run's.
    let running = todo
        .iter()
        .filter(|(_, k)| statuses.get(*k) == Some(&Status::Running))
        .count()
        .saturating_sub(reclaimed);
    if running > 0 {
        tracing::info!(
            "{running} other job(s) are marked running by another run: those whose heartbeat \
             is older than the {}s lease are run again, the others are left to their run",
            options.lease_seconds
        );
    }
    Ok(todo)
}

/// A sweep total, and under it one bar per running job.
struct Bars {
    multi: MultiProgress,
    total: ProgressBar,
    job_style: ProgressStyle,
}

impl Bars {
    fn new(show: bool, jobs: usize) -> Self {
        let multi = MultiProgress::with_draw_target(if show {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        });
        let total = multi.add(ProgressBar::new(jobs as u64));
        total.set_style(
            ProgressStyle::with_template(
                "{bar:30} {pos}/{len} jobs  {elapsed_precise} (eta {eta})  {msg}",
            )
            .expect("valid template"),
        );
        let job_style = ProgressStyle::with_template(
            "  {prefix:40} {bar:20} {pos}/{len} steps  {per_sec}  eta {eta}  {msg}",
        )
        .expect("valid template");
        Self {
            multi,
            total,
            job_style,
        }
    }

    /// A bar of `steps` env steps named `label`.
    fn job(&self, label: &str, steps: u64) -> ProgressBar {
        let bar = self.multi.add(ProgressBar::new(steps));
        bar.set_style(self.job_style.clone());
        bar.set_prefix(label.to_string());
        bar
    }
}

/// How a claim attempt left a job.
enum Claimed {
    /// Another live run holds it.
    Elsewhere,
    /// Ours, from the start or from its checkpoint.
    Ours(Option<Checkpoint>),
}

/// What every job of one run shares: its claims' connection, the writer's channel, the steps
/// the heartbeats report, the bars and the work itself.
struct JobRun<'a, F> {
    options: &'a RunOptions,
    claim: &'a Claim,
    checkpoints: PathBuf,
    claims: Mutex<Store>,
    tx: Sender<Msg>,
    live: LiveSteps,
    writer_failed: Arc<AtomicBool>,
    bars: Bars,
    execute: &'a F,
}

impl<F> JobRun<'_, F>
where
    F: Fn(&JobSpec, &mut dyn Recorder) -> Result<Trained> + Sync,
{
    /// Claims `job` and runs it to its end, unless a stop came first or another run holds it.
    fn one(&self, job: &JobSpec, key: &str) -> Result<Ended> {
        let options = self.options;
        if options.stop.load(Ordering::Relaxed) || self.writer_failed.load(Ordering::Relaxed) {
            return Ok(Ended::NotStarted);
        }
        let resume = match self.claim_job(key)? {
            Claimed::Elsewhere => {
                self.bars.total.inc(1);
                return Ok(Ended::Elsewhere);
            }
            Claimed::Ours(resume) => resume,
        };
        let live_step = Arc::new(AtomicU64::new(resume.as_ref().map_or(0, |c| c.step)));
        lock(&self.live).push((key.to_string(), live_step.clone()));
        let label = format!("{} {} seed {}", job.method, job.env, job.seed);
        let bar = self.bars.job(&label, job.config.total_steps);
        let resumed = resume.is_some();
        if let Some(c) = &resume {
            bar.set_position(c.step);
            self.bars.multi.println(format!(
                "job {key} ({label}) resumes from its checkpoint of step {}",
                c.step
            ))?;
        }
        let job_memory = JobMemory::start();
        let tx = self.tx.clone();
        let mut recorder = ChannelRecorder {
            key,
            tx: &tx,
            live: live_step,
            writer_failed: &self.writer_failed,
            bar: &bar,
            stop: &options.stop,
            policy: &options.checkpoints,
            last: (resume.as_ref().map_or(0, |c| c.step), Instant::now()),
            path: checkpoint::path_of(&self.checkpoints, key),
            resume,
        };
        let outcome = run_one(job, &mut recorder, self.execute);
        lock(&self.live).retain(|(k, _)| k != key);
        bar.finish_and_clear();
        self.bars.multi.remove(&bar);
        let _ = tx.send(Msg::Finish {
            key: key.to_string(),
            outcome: outcome.clone(),
            memory: PeakMemory {
                process_mb: peak_rss_mb(),
                job_mb: job_memory.peak_mb(),
            },
        });
        match &outcome {
            Outcome::Done(s) => self
                .bars
                .total
                .set_message(format!("{label}: {:.1}", s.final_return)),
            Outcome::Failed(e) => self
                .bars
                .multi
                .println(format!("job {key} ({label}) failed: {e}"))?,
            Outcome::Interrupted => self
                .bars
                .multi
                .println(format!("job {key} ({label}) interrupted"))?,
        }
        self.bars.total.inc(1);
        Ok(Ended::Ran(outcome, resumed))
    }

    /// Claims `key` in the database and, once it is ours, the checkpoint to resume from: the
    /// temporary files a dead holder left half-written go, and so does a checkpoint that
    /// cannot be read (the job then starts over).
    fn claim_job(&self, key: &str) -> Result<Claimed> {
        let path = checkpoint::path_of(&self.checkpoints, key);
        let stored = Checkpoint::step_of(&path, key);
        let resume_from = stored.as_ref().ok().copied().flatten();
        let mut claims = self
            .claims
            .lock()
            .map_err(|_| anyhow::anyhow!("a job panicked while claiming"))?;
        let Some(attempt) =
            claims.claim(key, self.claim, self.options.lease_seconds, resume_from)?
        else {
            return Ok(Claimed::Elsewhere);
        };
        checkpoint::remove_temporaries(&self.checkpoints, key);
        if let Err(why) = &stored {
            tracing::warn!("job {key}: ignoring its checkpoint ({why}); starting over");
            let _ = std::fs::remove_file(&path);
        }
        let resume = match resume_from.map(|step| (step, Checkpoint::read(&path))) {
            Some((step, Ok(Some(c)))) if c.step == step && c.key == key => Some(c),
            Some((_, read)) => {
                let why = read.err().map_or("it changed".into(), |e| e.to_string());
                tracing::warn!("job {key}: its checkpoint is unusable ({why}); starting over");
                let _ = std::fs::remove_file(&path);
                claims.start_over(key, attempt)?;
                None
            }
            None => None,
        };
        Ok(Claimed::Ours(resume))
    }
}

/// The most seconds left of the leases of the jobs another run held, were that run to have
/// died.
fn lease_left(
    catalog: &Arc<Catalog>,
    options: &RunOptions,
    outcomes: &[(String, Ended)],
) -> Result<Option<f64>> {
    let elsewhere: Vec<&String> = outcomes
        .iter()
        .filter(|(_, e)| matches!(e, Ended::Elsewhere))
        .map(|(k, _)| k)
        .collect();
    if elsewhere.is_empty() {
        return Ok(None);
    }
    Ok(Store::open(&options.db, catalog)?
        .running(None)?
        .iter()
        .filter(|r| elsewhere.contains(&&r.job_key))
        .filter_map(|r| r.heartbeat_age_seconds)
        .map(|age| (options.lease_seconds - age).max(0.0))
        .reduce(f64::max))
}

impl RunReport {
    /// Counts each job's end.
    fn count(&mut self, outcomes: Vec<(String, Ended)>) {
        for (key, ended) in outcomes {
            match ended {
                Ended::Elsewhere => self.elsewhere += 1,
                Ended::NotStarted => self.not_started += 1,
                Ended::Ran(outcome, resumed) => {
                    self.resumed += usize::from(resumed);
                    match outcome {
                        Outcome::Done(_) => self.done += 1,
                        Outcome::Failed(e) => self.failed.push((key, e)),
                        Outcome::Interrupted => self.interrupted += 1,
                    }
                }
            }
        }
    }
}

fn lock<T>(mutex: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// After the run failed with `error` (a write to a full disk, say; the jobs have stopped): gives
/// the jobs it holds back where the database still takes it, and says what is left.
fn give_back(
    (db, catalog): (&Path, &Arc<Catalog>),
    worker: &str,
    error: anyhow::Error,
    lease: f64,
) -> anyhow::Error {
    let released = Store::open(db, catalog).and_then(|mut store| store.release(worker));
    match released {
        Ok(n) => anyhow::anyhow!(
            "the run could not go on: {error:#}. It stopped its jobs and gave {n} of them \
             back (pending): the next run resumes each from its last saved checkpoint, or \
             starts it over"
        ),
        Err(again) => anyhow::anyhow!(
            "the run could not go on: {error:#}. Giving its jobs back failed too ({:#}): they stay \
             marked running by this run, which has ended, so the next run on this host claims \
             them at once (a run on another host after the {lease}s lease)",
            anyhow::Error::from(again)
        ),
    }
}

/// Lets this run claim at once the jobs of `todo` that a gone run of this host holds; returns
/// how many.
fn claim_from_gone_holders(store: &Store, todo: &[(&JobSpec, &String)]) -> Result<usize> {
    let wanted: std::collections::HashSet<&String> = todo.iter().map(|(_, k)| *k).collect();
    let mut reclaimed = 0;
    for (worker, keys) in store.holders()? {
        let ours = keys.iter().filter(|k| wanted.contains(k)).count();
        if ours == 0 {
            continue;
        }
        if let Some(why) = holder::gone(&worker) {
            tracing::info!(
                "{ours} job(s) are held by run {worker}, which is gone ({why}): claiming them \
                 now, as if its lease had run out"
            );
            store.expire(&worker)?;
            reclaimed += ours;
        }
    }
    Ok(reclaimed)
}

/// What became of a job this run meant to run.
enum Ended {
    /// Another live run holds it.
    Elsewhere,
    /// A stop was requested before it started.
    NotStarted,
    /// It ran (resuming from a checkpoint or not) to this outcome.
    Ran(Outcome, bool),
}

/// The order to run jobs in, as indices into `steps` (each job's checkpointed step, if it has
/// one): jobs with checkpoints first, the furthest along first, then the others in their
/// sweep order.
fn resume_first(steps: &[Option<u64>]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..steps.len()).collect();
    // Stable: ties keep the sweep's order.
    order.sort_by_key(|&i| std::cmp::Reverse(steps[i].map_or(0, |s| s + 1)));
    order
}

/// Runs one job, turning an error or a panic into a failed outcome with its message.
fn run_one<F>(job: &JobSpec, recorder: &mut ChannelRecorder, execute: &F) -> Outcome
where
    F: Fn(&JobSpec, &mut dyn Recorder) -> Result<Trained> + Sync,
{
    match catch_unwind(AssertUnwindSafe(|| execute(job, recorder))) {
        Ok(Ok(Trained::Finished(summary))) => Outcome::Done(summary),
        Ok(Ok(Trained::Stopped { .. })) => Outcome::Interrupted,
        Ok(Err(e)) => Outcome::Failed(format!("{e:#}")),
        Err(panic) => Outcome::Failed(format!("panicked: {}", panic_message(panic.as_ref()))),
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// The writer: commits whatever has arrived as one transaction, then moves the checkpoints
/// that came with it into place and removes those of jobs that ended (in `dir`; done jobs'
/// stay with `keep`); waits for more; renews `worker`'s heartbeats every `beat`, with the
/// steps of `live`.
fn write_all(
    mut store: Store,
    rx: Receiver<Msg>,
    worker: &str,
    beat: Duration,
    dir: &Path,
    keep: bool,
    live: &LiveSteps,
) -> Result<(), StoreError> {
    // A checkpoint renamed into place must not outlive, in a crash, the rows it covers.
    store.set_synchronous_full()?;
    let mut last_beat = Instant::now();
    loop {
        if last_beat.elapsed() >= beat {
            let steps: Vec<(String, u64)> = lock(live)
                .iter()
                .map(|(key, step)| (key.clone(), step.load(Ordering::Relaxed)))
                .collect();
            store.heartbeat(worker, &steps)?;
            last_beat = Instant::now();
        }
        let first = match rx.recv_timeout(beat) {
            Ok(msg) => msg,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        };
        let mut batch = vec![first];
        while batch.len() < 1024 {
            match rx.try_recv() {
                Ok(msg) => batch.push(msg),
                Err(_) => break,
            }
        }
        // Committed in segments that end at a checkpoint: it goes into place once the rows
        // sent before it are committed, and before what was sent after it (an interrupted
        // job's finish, which lets another run claim it) is.
        let mut rest = &batch[..];
        while !rest.is_empty() {
            let end = rest
                .iter()
                .position(|m| matches!(m, Msg::Checkpoint { .. }))
                .map_or(rest.len(), |i| i + 1);
            let (segment, after) = rest.split_at(end);
            commit(&mut store, segment, worker)?;
            for msg in segment {
                if let Err(e) = move_files(&store, msg, worker, dir, keep) {
                    tracing::warn!("checkpoint files in {}: {e}", dir.display());
                }
            }
            rest = after;
        }
    }
}

/// Commits the records of `msgs` in one transaction.
fn commit(store: &mut Store, msgs: &[Msg], worker: &str) -> Result<(), StoreError> {
    store.transaction(|s| {
        for msg in msgs {
            match msg {
                Msg::Eval { key, record } => s.add_eval(key, record)?,
                Msg::Probe {
                    key,
                    step,
                    obs,
                    probe,
                } => s.add_probe(key, *step, obs, probe)?,
                Msg::Finish {
                    key,
                    outcome,
                    memory,
                } => s.finish(key, worker, outcome, memory)?,
                Msg::Checkpoint { .. } => {}
            }
        }
        Ok(())
    })
}

/// After its records are committed: a checkpoint renamed into place, or the checkpoint of a job
/// that ended removed (done jobs' kept with `keep`), where `worker` still holds the job.
fn move_files(
    store: &Store,
    msg: &Msg,
    worker: &str,
    dir: &Path,
    keep: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let absent_ok = |r: std::io::Result<()>| match r {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        other => other,
    };
    match msg {
        Msg::Checkpoint {
            key,
            temporary,
            path,
        } => {
            if store.held(key, worker, "running")? {
                std::fs::rename(temporary, path)?;
            } else {
                absent_ok(std::fs::remove_file(temporary))?;
            }
        }
        Msg::Finish { key, outcome, .. } => {
            let status = match outcome {
                Outcome::Done(_) if keep => return Ok(()),
                Outcome::Done(_) => "done",
                Outcome::Failed(_) => "failed",
                Outcome::Interrupted => return Ok(()),
            };
            if store.held(key, worker, status)? {
                absent_ok(std::fs::remove_file(checkpoint::path_of(dir, key)))?;
            }
        }
        Msg::Eval { .. } | Msg::Probe { .. } => {}
    }
    Ok(())
}

/// Peak resident memory of this process (all jobs in it), from /proc on Linux.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// The commit this binary was built from (`build.rs`; `-dirty` when built from uncommitted
/// changes), which `SAVO_GIT_COMMIT` overrides.
fn git_commit() -> String {
    std::env::var("SAVO_GIT_COMMIT").unwrap_or_else(|_| env!("SAVO_BUILD_COMMIT").to_string())
}

#[cfg(test)]
mod tests {
    use super::resume_first;

    #[test]
    fn checkpointed_jobs_run_first_the_furthest_first_then_the_sweeps_order() {
        let steps = [None, Some(500), None, Some(0), Some(2000), None];
        assert_eq!(resume_first(&steps), [4, 1, 3, 0, 2, 5]);
        assert_eq!(resume_first(&[None, None]), [0, 1]);
    }
}
