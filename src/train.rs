//! One training job: env + agent + replay, periodic noise-free evaluation, records out.
//!
//! `savo-sweep train` and every sweep job run through `train`, so a single job and a grid
//! share one code path.

use crate::agent::{
    self, Acting, Agent, AgentContext, AgentEntry, EpsilonSchedule, ListTrace, QProbe,
};
use crate::catalog::Catalog;
use crate::checkpoint::{Checkpoint, CheckpointError, Persist, Snapshot};
use crate::config::{CANONICAL_ORDER, Checked};
use crate::env::{self, ActionSet, EnvEntry, VecEnv};
use crate::list_eval::{ListEval, Reselect};
use crate::metrics;
use crate::nn::{Compute, DeviceError, DeviceKind, FlushDenormals};
use crate::replay::ReplayBuffer;
use crate::streams::{self, EnvStream, Stream};
use burn::tensor::Device;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use std::io::Write;
use std::sync::Arc;
use std::time::Instant;

/// Version of the crate's hyperparameter defaults, part of every job key: bump it when a
/// default value changes meaning, or a job's curve otherwise changes beyond rounding (adding a
/// hyperparameter does not need a bump).
///
/// Version 2: SAVO's successive critics fit the stored proposals (`successive_data`).
/// Version 3: the evaluation env draws from its own stream (`streams::EnvStream`).
pub const DEFAULTS_VERSION: u32 = 3;

/// How job keys are made, stored in each database (`meta.job_key_scheme`) so that one made
/// under an earlier scheme is rekeyed when opened (`store`). Scheme 1 hashed every
/// hyperparameter that differs from its default; scheme 2 only those the job reads.
pub const KEY_SCHEME: u32 = 2;

/// A job key: 16 hex digits of the BLAKE3 hash of a canonical JSON.
fn key_of(canonical: &str) -> String {
    blake3::hash(canonical.as_bytes()).to_hex()[..16].to_string()
}

/// A fully resolved job: what runs and what its key is hashed from. It carries the catalog it
/// was resolved against, which builds its agent and task and says which keys it reads.
#[derive(Clone, Serialize)]
pub struct JobSpec {
    pub method: String,
    pub env: String,
    pub seed: u64,
    pub config: Checked,
    #[serde(skip)]
    pub catalog: Arc<Catalog>,
}

/// Jobs are alike when they run the same thing: the catalogs they carry are not compared.
impl PartialEq for JobSpec {
    fn eq(&self, other: &Self) -> bool {
        (&self.method, &self.env, self.seed, &self.config)
            == (&other.method, &other.env, other.seed, &other.config)
    }
}

impl std::fmt::Debug for JobSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JobSpec")
            .field("method", &self.method)
            .field("env", &self.env)
            .field("seed", &self.seed)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl JobSpec {
    /// Canonical JSON of the job: method, env, seed and the hyperparameters the job reads
    /// ([`Catalog::reads_key`]: the run keys, the TD3 base, and its method's and its task's own)
    /// that differ from the crate's defaults, in a fixed order, with the defaults' version.
    ///
    /// Leaving defaults out keeps every stored key valid when a new hyperparameter arrives (its
    /// default must reproduce the old behaviour); changing a default's meaning, or what a job
    /// computes, bumps `DEFAULTS_VERSION` instead, which changes every key. Leaving out the
    /// keys the job does not read gives one key to the jobs that compute the same thing (a
    /// `td3` job beside a grid of SAVO's summarizers); databases stored before
    /// ([`KEY_SCHEME`] 1, which hashed every key) are rekeyed when opened.
    pub fn canonical_json(&self) -> String {
        self.canonical_json_under(KEY_SCHEME)
    }

    /// The canonical JSON under key scheme `scheme` (1 or 2, see [`KEY_SCHEME`]).
    fn canonical_json_under(&self, scheme: u32) -> String {
        let defaults = self.catalog.defaults();
        let reads = |key: &str| self.catalog.reads_key(&self.method, &self.env, key);
        let mut changed: Vec<(String, Value)> = self
            .config
            .to_map()
            .into_iter()
            .filter(|(key, value)| defaults.get(key) != Some(value))
            .filter(|(key, _)| scheme < 2 || reads(key))
            .collect();
        let rank = |key: &str| CANONICAL_ORDER.iter().position(|k| *k == key);
        // Stable: keys declared after the table keep their declaration order.
        changed.sort_by_key(|(key, _)| rank(key).unwrap_or(usize::MAX));
        let changed: Map<String, Value> = changed.into_iter().collect();
        serde_json::to_string(&json!({
            "defaults": DEFAULTS_VERSION,
            "method": self.method,
            "env": self.env,
            "seed": self.seed,
            "config": changed,
        }))
        .expect("job serializes")
    }

    /// The job key: 16 hex digits of the BLAKE3 hash of the canonical JSON.
    pub fn key(&self) -> String {
        key_of(&self.canonical_json())
    }

    /// The key this job had under key scheme `scheme` (for rekeying a stored database).
    pub fn key_under(&self, scheme: u32) -> String {
        key_of(&self.canonical_json_under(scheme))
    }

    /// The job a database stored: its method, task, seed and resolved config (every key set),
    /// checked as a job resolved now is.
    pub fn stored(
        catalog: &Arc<Catalog>,
        method: &str,
        env: &str,
        seed: u64,
        config: &Value,
    ) -> Result<Self, ResolveError> {
        let entry = catalog.method(method)?;
        let env_entry = catalog.task(env)?;
        let config: crate::config::TrainConfig =
            serde_json::from_value(config.clone()).map_err(|e| {
                crate::config::ConfigError::BadValue {
                    key: "config".into(),
                    message: e.to_string(),
                }
            })?;
        let config = catalog.schema().check(config)?;
        Self::accepted(catalog, (entry, env_entry), seed, config)
    }

    /// Builds a job from a method, env, seed and overrides over the env's and SPEC's defaults,
    /// validating the result for the method.
    pub fn resolve(
        catalog: &Arc<Catalog>,
        method: &str,
        env_name: &str,
        seed: u64,
        overrides: &Map<String, Value>,
    ) -> Result<Self, ResolveError> {
        let entry = catalog.method(method)?;
        let env_entry = catalog.task(env_name)?;
        let mut all: Map<String, Value> = (env_entry.defaults)()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        all.extend(overrides.clone());
        let config = catalog.schema().resolve(&all)?;
        Self::accepted(catalog, (entry, env_entry), seed, config)
    }

    /// The job of `config` (checked by the schema), once its method and its task accept it.
    fn accepted(
        catalog: &Arc<Catalog>,
        (method, env): (&AgentEntry, &EnvEntry),
        seed: u64,
        config: Checked,
    ) -> Result<Self, ResolveError> {
        catalog.validate(method, &config, env.discrete)?;
        // The schema checked each key by its first declaration; the job's own task checks by its.
        env.check(&config)?;
        Ok(Self {
            method: method.name.to_string(),
            env: env.name.to_string(),
            seed,
            config,
            catalog: catalog.clone(),
        })
    }
}

/// Why a method, env and overrides make no job.
#[derive(Debug, thiserror::Error)]
pub enum ResolveError {
    #[error(transparent)]
    Method(#[from] agent::AgentError),
    #[error(transparent)]
    Env(#[from] env::EnvError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

/// Why a job could not train to its end.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Device(#[from] DeviceError),
    #[error(transparent)]
    Env(#[from] env::EnvError),
    #[error(transparent)]
    Method(#[from] agent::AgentError),
    #[error("the checkpoint handed over is job {found}'s, not {expected}'s")]
    WrongCheckpoint { found: String, expected: String },
    #[error("resuming from the checkpoint of step {step}")]
    Resume {
        step: u64,
        #[source]
        source: CheckpointError,
    },
    /// A value went NaN or infinite (`what`: the eval return or a metric's name).
    #[error("diverged at step {step}: {what} is {value}")]
    Diverged { step: u64, what: String, value: f64 },
    /// A stop, to a caller that never asks for one ([`Trained::finished`]).
    #[error("stopped on request at env step {step}")]
    Stopped { step: u64 },
}

impl ResolveError {
    /// The hyperparameter at fault, where the error names one (sweep files point at its line).
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Method(err) => err.key(),
            Self::Config(err) => Some(err.key()),
            Self::Env(_) => None,
        }
    }
}

/// One evaluation point of a learning curve.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalRecord {
    pub step: u64,
    pub return_mean: f64,
    pub return_std: f64,
    pub wall_seconds: f64,
    /// Task metrics (e.g. regret), training-episode returns and agent diagnostics.
    pub metrics: Vec<(String, f64)>,
}

impl EvalRecord {
    /// The value of metric `name` at this evaluation, where the job records it.
    pub fn metric(&self, name: &str) -> Option<f64> {
        self.metrics
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| *v)
    }
}

/// Totals of a finished job.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    pub env_steps: u64,
    pub wall_seconds: f64,
    pub steps_per_second: f64,
    pub param_count: usize,
    pub final_return: f64,
}

/// Where a job's evaluations go (the sweep's database writer, a test's vector).
pub trait Recorder {
    fn eval(&mut self, record: EvalRecord);
    /// A Q-landscape probe taken at `step` in state `obs`.
    fn probe(&mut self, _step: u64, _obs: &[f32], _probe: QProbe) {}
    /// The env step the job has reached, told after every vector step.
    fn progress(&mut self, _step: u64) {}
    /// Whether the job should stop now (Ctrl-C, Slurm's SIGTERM): `train` then returns
    /// [`Trained::Stopped`].
    fn stop_requested(&self) -> bool {
        false
    }
    /// The checkpoint this job resumes from, handed over once, at its start.
    fn resume(&mut self) -> Option<Checkpoint> {
        None
    }
    /// Whether to save a checkpoint now, at env step `step`; `stopping` when the job is about
    /// to stop on request.
    fn checkpoint_due(&mut self, _step: u64, _stopping: bool) -> bool {
        false
    }
    /// Stores the checkpoint of env step `step`, whose body `write` streams out.
    fn save_checkpoint(
        &mut self,
        _step: u64,
        _write: &mut WriteBody,
    ) -> Result<(), CheckpointError> {
        Ok(())
    }
}

/// Streams a checkpoint's body into a writer.
pub type WriteBody<'a> = dyn FnMut(&mut dyn Write) -> Result<(), CheckpointError> + 'a;

/// How a training run ended, when nothing went wrong.
#[derive(Debug, Clone, PartialEq)]
pub enum Trained {
    /// It ran its whole budget.
    Finished(TrainSummary),
    /// It stopped on request (Ctrl-C, Slurm's SIGTERM) at env step `step`, after saving its
    /// checkpoint: not a failure, it runs again later.
    Stopped { step: u64 },
}

impl Trained {
    /// The summary of a run that finished; a stop, for a caller that never asks for one, is
    /// an error.
    pub fn finished(self) -> Result<TrainSummary, TrainError> {
        match self {
            Self::Finished(summary) => Ok(summary),
            Self::Stopped { step } => Err(TrainError::Stopped { step }),
        }
    }
}

impl Recorder for Vec<EvalRecord> {
    fn eval(&mut self, record: EvalRecord) {
        self.push(record);
    }
}

/// The trainer's own state between two env steps: with the agent's, the envs' and the replay
/// buffer's, everything a checkpoint holds.
#[derive(Serialize, Deserialize)]
struct Progress {
    step: u64,
    next_eval: u64,
    /// Transitions since the last update phase (counted once learning has started).
    since_update: u64,
    updates: u64,
    /// Warm-up actions and minibatch draws.
    rng: ChaCha8Rng,
    obs: Vec<f32>,
    episode_return: Vec<f64>,
    /// Training episodes ended since the last evaluation.
    finished_returns: Vec<f64>,
    last_return: f64,
    /// Probe steps still to come.
    probes: Vec<u64>,
    /// Wall time of the attempts this one resumes.
    elapsed_before: f64,
}

/// What a job is made of while it trains: a checkpoint saves and restores `progress`, the
/// agent, both envs and the replay buffer.
struct Run<'j> {
    job: &'j JobSpec,
    started: Instant,
    compute: Compute,
    progress: Progress,
    agent: Box<dyn Agent>,
    env: Box<dyn VecEnv>,
    evaluator: Evaluator,
    replay: ReplayBuffer,
    /// Discrete tasks' items, which warm-up actions are drawn among.
    action_set: Option<Arc<ActionSet>>,
    /// The actions as the envs take them (`VecEnv::env_actions`), reused every step.
    env_actions: Vec<f32>,
    /// The exploration noise's scale over training (epsilon).
    noise_scale: EpsilonSchedule,
}

/// Trains `job` on `device`, sending each evaluation to `recorder`, from the checkpoint it
/// hands over if any, and saving checkpoints when it says. Errors (including divergence to a
/// non-finite value) end the job; the caller records them.
///
/// The loop is four phases: evaluate (on schedule, and always at the end, whose return is
/// the curve's last point), checkpoint (when the recorder says), collect one step of every
/// env copy, and learn (the update phases that step made due).
pub fn train(
    job: &JobSpec,
    device: DeviceKind,
    recorder: &mut dyn Recorder,
) -> Result<Trained, TrainError> {
    let _denormals = FlushDenormals::set(job.config.flush_denormals);
    let mut run = Run::new(job, device)?;
    if let Some(checkpoint) = recorder.resume() {
        run.resume(&checkpoint)?;
    }
    loop {
        if run.evaluation_due() {
            run.evaluate(recorder)?;
        }
        if run.finished() {
            return Ok(Trained::Finished(run.summary()));
        }
        let step = run.progress.step;
        recorder.progress(step);
        let stopping = recorder.stop_requested();
        if recorder.checkpoint_due(step, stopping) {
            run.checkpoint(recorder);
        }
        if stopping {
            return Ok(Trained::Stopped { step });
        }
        run.collect();
        run.learn();
    }
}

impl<'j> Run<'j> {
    /// The job's envs (training and evaluation), agent and replay buffer, at step 0.
    fn new(job: &'j JobSpec, device: DeviceKind) -> Result<Self, TrainError> {
        let config = &job.config;
        let started = Instant::now();
        let compute = Compute::new(device)?;
        let catalog = &job.catalog;
        let mut env = catalog.env(&job.env, config, config.num_envs)?;
        let evaluator = Evaluator::new(
            catalog.env(&job.env, config, config.eval_episodes)?,
            streams::evaluation_env_seed(job.seed),
        );
        let obs_dim = env.observation_space().dim();
        let act_dim = env.action_space().dim();
        let action_set = env.action_set();
        let agent = catalog.agent(
            &job.method,
            AgentContext {
                config,
                obs_dim,
                act_dim,
                compute: compute.clone(),
                seed: job.seed,
                action_set: action_set.clone(),
            },
        )?;
        let replay = ReplayBuffer::new(config.buffer_size, obs_dim, act_dim, agent.replay_extras());
        let n = config.num_envs;
        let mut probes = config.probe_steps.clone();
        probes.sort_unstable();
        let progress = Progress {
            step: 0,
            next_eval: 0,
            since_update: 0,
            updates: 0,
            rng: streams::stream(job.seed, Stream::Trainer),
            obs: env.reset(streams::training_env_seed(job.seed)),
            episode_return: vec![0.0; n],
            finished_returns: Vec::new(),
            last_return: f64::NAN,
            probes,
            elapsed_before: 0.0,
        };
        Ok(Self {
            job,
            started,
            compute,
            progress,
            agent,
            env,
            evaluator,
            replay,
            action_set,
            env_actions: vec![0.0f32; n * act_dim],
            noise_scale: EpsilonSchedule::actor_noise(config),
        })
    }

    /// Puts the run in the state of `checkpoint`, which must be this job's.
    fn resume(&mut self, checkpoint: &Checkpoint) -> Result<(), TrainError> {
        if checkpoint.key != self.job.key() {
            return Err(TrainError::WrongCheckpoint {
                found: checkpoint.key.clone(),
                expected: self.job.key(),
            });
        }
        let device = self.compute.plain.clone();
        self.restore(&checkpoint.body, &device)
            .map_err(|source| TrainError::Resume {
                step: checkpoint.step,
                source,
            })
    }

    /// Wall time of this job: the attempts resumed and this one so far.
    fn elapsed(&self) -> f64 {
        self.progress.elapsed_before + self.started.elapsed().as_secs_f64()
    }

    fn finished(&self) -> bool {
        self.progress.step >= self.job.config.total_steps
    }

    fn evaluation_due(&self) -> bool {
        self.progress.step >= self.progress.next_eval || self.finished()
    }

    /// Evaluate: the noise-free return and the task's metrics, the agent's evaluation
    /// variants and diagnostics, training returns since the last evaluation, and the
    /// Q-landscape probes due; sent to `recorder` unless a value is not finite.
    fn evaluate(&mut self, recorder: &mut dyn Recorder) -> Result<(), TrainError> {
        let step = self.progress.step;
        let agent = &mut self.agent;
        let gamma = self.job.config.gamma;
        let draws = agent.greedy_acting_draws();
        let mut greedy = |obs: &[f32]| {
            let actions = agent.act(obs, Acting::Greedy);
            (actions, agent.take_list_trace())
        };
        let mut record = self.evaluator.run(&mut greedy, step, gamma, None);
        // A traced list is evaluated again under the other selection rules; the agent's own
        // variants (actor 0 alone, the link ablations) after them.
        let traced = record
            .metric(&metrics::EVAL_CHOSEN_SHARE.named(0))
            .is_some()
            && !draws;
        let regions = record.metric(&metrics::INVALID_SHARE.named(0)).is_some();
        let mut variants: Vec<(&str, EvalRecord)> = Vec::new();
        for rule in Reselect::applicable(traced, regions) {
            let other = self.evaluator.run(&mut greedy, step, gamma, Some(rule));
            variants.push((rule.name(), other));
        }
        for variant in agent.eval_variants() {
            let other = self.evaluator.run(
                &mut |obs| {
                    let actions = agent.act_variant(obs, variant);
                    // A variant's own choice among proposals is not the list's to diagnose.
                    agent.take_list_trace();
                    (actions, None)
                },
                step,
                gamma,
                None,
            );
            variants.push((variant, other));
        }
        for (variant, other) in variants {
            record
                .metrics
                .push(metrics::RETURN_VARIANT.nth(variant, other.return_mean));
            if let Some(length) = other.metric(metrics::EPISODE_LENGTH.name) {
                record
                    .metrics
                    .push(metrics::LENGTH_VARIANT.nth(variant, length));
            }
        }
        let p = &mut self.progress;
        if p.probes.first().is_some_and(|probe| *probe <= step) {
            p.probes.retain(|probe| *probe > step);
            let obs = self.evaluator.probe_obs.clone();
            for probe in agent.q_landscape(&obs, self.job.config.probe_grid) {
                recorder.probe(step, &obs, probe);
            }
        }
        record.wall_seconds = self.elapsed();
        let p = &mut self.progress;
        if !p.finished_returns.is_empty() {
            let returns = &p.finished_returns;
            let mean = returns.iter().sum::<f64>() / returns.len() as f64;
            record.metrics.push(metrics::TRAIN_RETURN.value(mean));
            p.finished_returns.clear();
        }
        record
            .metrics
            .push(metrics::UPDATES.value(p.updates as f64));
        record.metrics.extend(self.agent.diagnostics());
        check_finite(&record)?;
        p.last_return = record.return_mean;
        recorder.eval(record);
        p.next_eval = (step / self.job.config.eval_every + 1) * self.job.config.eval_every;
        Ok(())
    }

    /// Checkpoint: hands `recorder` the run's state to store. A failure leaves the previous
    /// checkpoint in place and the job going (a full disk must not end it).
    fn checkpoint(&mut self, recorder: &mut dyn Recorder) {
        // The saved wall time counts this attempt up to now.
        let live = self.progress.elapsed_before;
        self.progress.elapsed_before = self.elapsed();
        let step = self.progress.step;
        let saved = recorder.save_checkpoint(step, &mut |out| self.save(out));
        self.progress.elapsed_before = live;
        if let Err(e) = saved {
            tracing::warn!("job {}: no checkpoint at step {step}: {e}", self.job.key());
        }
    }

    /// Collect: one step of every env copy, with uniformly random actions during warm-up and
    /// the agent's exploring ones after it, into the replay buffer.
    fn collect(&mut self) {
        let config = &self.job.config;
        let p = &mut self.progress;
        let n = config.num_envs;
        let (actions, extras) = if p.step < config.warmup_steps {
            let rng = &mut p.rng;
            let actions: Vec<f32> = match &self.action_set {
                // Uniformly random items, as their representations.
                Some(set) => (0..n)
                    .flat_map(|_| set.rep(rng.random_range(0..set.len())).to_vec())
                    .collect(),
                None => (0..self.env_actions.len())
                    .map(|_| rng.random_range(-1.0f32..=1.0))
                    .collect(),
            };
            let extras = self.agent.warmup_extras(&actions);
            (actions, extras)
        } else {
            let scale = self
                .noise_scale
                .at(p.step.saturating_sub(config.warmup_steps));
            let actions = self.agent.act(&p.obs, Acting::Explore(scale));
            (actions, self.agent.take_extras())
        };
        self.env.env_actions(&actions, &mut self.env_actions);
        let out = self.env.step(&self.env_actions);
        self.replay.push_step(&p.obs, &actions, &out, &extras);
        let done: Vec<bool> = (0..n).map(|i| out.done(i)).collect();
        for (i, ret) in p.episode_return.iter_mut().enumerate() {
            *ret += out.reward[i];
            if done[i] {
                p.finished_returns.push(*ret);
                *ret = 0.0;
            }
        }
        self.agent.observe(&done);
        p.obs = out.obs;
        p.step += n as u64;
    }

    /// Learn: once warm-up is over, `updates_per_phase` updates for every `update_every`
    /// transitions collected since the last phase, each on a fresh minibatch.
    fn learn(&mut self) {
        let config = &self.job.config;
        let p = &mut self.progress;
        if p.step < config.warmup_steps {
            return;
        }
        p.since_update += config.num_envs as u64;
        let phases = p.since_update / config.update_every;
        p.since_update %= config.update_every;
        for _ in 0..phases as usize * config.updates_per_phase {
            let batch = self.replay.sample(config.batch_size, &mut p.rng);
            self.agent.update(&batch);
            p.updates += 1;
        }
    }

    fn summary(&self) -> TrainSummary {
        let wall_seconds = self.elapsed();
        let step = self.progress.step;
        TrainSummary {
            env_steps: step,
            wall_seconds,
            steps_per_second: step as f64 / wall_seconds.max(1e-9),
            param_count: self.agent.param_count(),
            final_return: self.progress.last_return,
        }
    }

    /// Streams the body of a checkpoint: the progress, then each component's parts, then the
    /// replay buffer (written straight from its rows, never copied).
    fn save(&mut self, out: &mut dyn Write) -> Result<(), CheckpointError> {
        postcard::to_io(&self.progress, &mut *out)?;
        for parts in [
            Snapshot::save(self.agent.as_mut())?,
            Snapshot::save(self.env.as_mut())?,
            Snapshot::save(self.evaluator.env.as_mut())?,
        ] {
            postcard::to_io(&parts, &mut *out)?;
        }
        postcard::to_io(&self.replay, &mut *out)?;
        Ok(())
    }

    /// Puts the run in the state `body` (written by `save` for the same job) holds.
    fn restore(&mut self, body: &[u8], device: &Device) -> Result<(), CheckpointError> {
        let (progress, mut rest): (Progress, _) = postcard::take_from_bytes(body)?;
        for component in [
            self.agent.as_mut() as &mut dyn Persist,
            self.env.as_mut(),
            self.evaluator.env.as_mut(),
        ] {
            let (parts, after): (Vec<Vec<u8>>, _) = postcard::take_from_bytes(rest)?;
            Snapshot::restore(component, parts, device)?;
            rest = after;
        }
        let (replay, rest): (ReplayBuffer, _) = postcard::take_from_bytes(rest)?;
        if !rest.is_empty() || !replay.same_shape(&self.replay) {
            return Err(CheckpointError::Invalid(
                "the checkpoint's replay buffer does not fit this job".into(),
            ));
        }
        self.progress = progress;
        self.replay = replay;
        Ok(())
    }
}

fn check_finite(record: &EvalRecord) -> Result<(), TrainError> {
    let diverged = |what: &str, value: f64| TrainError::Diverged {
        step: record.step,
        what: what.to_string(),
        value,
    };
    if !record.return_mean.is_finite() {
        return Err(diverged("eval return", record.return_mean));
    }
    match record.metrics.iter().find(|(_, v)| !v.is_finite()) {
        Some((name, value)) => Err(diverged(name, *value)),
        None => Ok(()),
    }
}

/// A noise-free acting rule: the actions for a batch of observations, and the trace of its
/// choice among proposals where it has a list.
type TracedPolicy<'a> = dyn FnMut(&[f32]) -> (Vec<f32>, Option<ListTrace>) + 'a;

/// Noise-free evaluation: one episode per copy of a separately seeded env, all copies at once.
struct Evaluator {
    env: Box<dyn VecEnv>,
    seed: u64,
    /// The first state of the first evaluation episode: where Q-landscapes are probed.
    probe_obs: Vec<f32>,
}

impl Evaluator {
    fn new(mut env: Box<dyn VecEnv>, seed: u64) -> Self {
        let dim = env.observation_space().dim();
        let probe_obs = env.reset_on(seed, EnvStream::Evaluation)[..dim].to_vec();
        Self {
            env,
            seed,
            probe_obs,
        }
    }

    /// One episode per copy with the noise-free `policy`, diagnosing its list per index where
    /// it traces its choices (`list_eval`, discounting by `gamma`).
    /// With `reselect`, a traced list executes that rule's pick instead of the agent's, and
    /// its diagnostics are not gathered.
    fn run(
        &mut self,
        policy: &mut TracedPolicy,
        step: u64,
        gamma: f64,
        reselect: Option<Reselect>,
    ) -> EvalRecord {
        let n = self.env.num_envs();
        let metric_names: Vec<String> = self
            .env
            .metric_names()
            .iter()
            .map(|s| s.to_string())
            .collect();
        let m = metric_names.len();
        let mut obs = self.env.reset_on(self.seed, EnvStream::Evaluation);
        let mut env_actions = vec![0.0f32; n * self.env.action_space().dim()];
        let mut returns = vec![0.0f64; n];
        let mut lengths = vec![0u64; n];
        let mut metric_sums = vec![0.0f64; n * m];
        let mut running = vec![true; n];
        let mut list: Option<ListEval> = None;
        while running.iter().any(|r| *r) {
            let (mut actions, trace) = policy(&obs);
            match (trace, reselect) {
                (Some(trace), Some(rule)) => {
                    if let Some(picked) = rule.actions(&trace, self.env.as_ref()) {
                        actions = picked;
                    }
                }
                (Some(trace), None) => list
                    .get_or_insert_with(|| ListEval::new(trace.len(), n, gamma))
                    .choose(&trace, &running, self.env.as_ref()),
                (None, _) => {}
            }
            self.env.env_actions(&actions, &mut env_actions);
            let out = self.env.step(&env_actions);
            for i in 0..n {
                if !running[i] {
                    continue;
                }
                if let Some(list) = &mut list {
                    list.reward(i, out.reward[i], out.done(i).then_some(out.terminated[i]));
                }
                returns[i] += out.reward[i];
                lengths[i] += 1;
                for j in 0..m {
                    metric_sums[i * m + j] += out.metrics[i * m + j];
                }
                running[i] = !out.done(i);
            }
            obs = out.obs;
        }
        let (mean, std) = mean_std(&returns);
        let summed = self.env.summed_metrics();
        let mut metrics: Vec<(String, f64)> = metric_names
            .into_iter()
            .enumerate()
            .map(|(j, name)| {
                let steps = |i: usize| {
                    if summed.contains(&name.as_str()) {
                        1.0
                    } else {
                        lengths[i] as f64
                    }
                };
                let per_episode: Vec<f64> =
                    (0..n).map(|i| metric_sums[i * m + j] / steps(i)).collect();
                (name, mean_std(&per_episode).0)
            })
            .collect();
        let (length, _) = mean_std(&lengths.iter().map(|l| *l as f64).collect::<Vec<_>>());
        metrics.push(metrics::EPISODE_LENGTH.value(length));
        metrics.extend(list.map(|list| list.metrics()).unwrap_or_default());
        EvalRecord {
            step,
            return_mean: mean,
            return_std: std,
            wall_seconds: 0.0,
            metrics,
        }
    }
}

/// Mean and population standard deviation.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn divergence_and_a_foreign_checkpoint_are_typed_errors_naming_what() {
        let record = |return_mean: f64, metric: f64| EvalRecord {
            step: 7,
            return_mean,
            return_std: 0.0,
            wall_seconds: 0.0,
            metrics: vec![("critic_loss".into(), metric)],
        };
        assert!(check_finite(&record(1.0, 0.5)).is_ok());
        let err = check_finite(&record(1.0, f64::NAN)).unwrap_err();
        assert!(
            matches!(&err, TrainError::Diverged { step: 7, what, .. } if what == "critic_loss"),
            "{err:?}"
        );
        assert_eq!(err.to_string(), "diverged at step 7: critic_loss is NaN");
        let err = check_finite(&record(f64::INFINITY, f64::NAN)).unwrap_err();
        assert_eq!(err.to_string(), "diverged at step 7: eval return is inf");

        let job = JobSpec::resolve(
            &crate::catalog::Catalog::builtin(),
            "td3",
            "landscape",
            0,
            &Map::new(),
        )
        .unwrap();
        let mut run = Run::new(&job, DeviceKind::Flex).unwrap();
        let foreign = Checkpoint {
            key: "0000000000000000".into(),
            step: 100,
            body: Vec::new(),
        };
        let err = run.resume(&foreign).unwrap_err();
        assert!(matches!(err, TrainError::WrongCheckpoint { .. }), "{err:?}");
        assert!(err.to_string().contains(&job.key()), "{err}");
    }

    #[test]
    fn job_key_depends_on_every_field() {
        let job = JobSpec::resolve(
            &crate::catalog::Catalog::builtin(),
            "td3",
            "pendulum",
            0,
            &Map::new(),
        )
        .unwrap();
        let mut other = job.clone();
        other.seed = 1;
        assert_ne!(job.key(), other.key());
        let other = JobSpec {
            config: job.config.clone().with(|c| c.gamma = 0.98).unwrap(),
            ..job.clone()
        };
        assert_ne!(job.key(), other.key());
        assert_eq!(job.key(), job.clone().key());
        assert_eq!(job.key().len(), 16);
        // Pinned: a key changes only when the job does, or DEFAULTS_VERSION is bumped.
        assert_eq!(
            job.canonical_json(),
            r#"{"defaults":3,"method":"td3","env":"pendulum","seed":0,"config":{"warmup_steps":1000}}"#
        );
        assert_eq!(job.key(), "3a03ea92f4c90b02");
        assert_eq!(
            job.config.warmup_steps, 1000,
            "pendulum's own default applies"
        );
    }

    /// The key `job` had under defaults version 2: its canonical JSON under key scheme 1 with
    /// that version. Release 3 moved every key by its version alone, so the keys release 2
    /// stored still pin what a configuration's canonical JSON was under scheme 1, which
    /// rekeying a stored database must reproduce (`store::rekey`).
    fn release_2_key(job: &JobSpec) -> String {
        let json = job.canonical_json_under(1);
        let version = format!(r#"{{"defaults":{DEFAULTS_VERSION},"#);
        assert!(json.starts_with(&version), "{json}");
        key_of(&json.replacen(&version, r#"{"defaults":2,"#, 1))
    }

    #[test]
    fn canonical_json_of_stored_configs_stays_as_it_was() {
        // Keys computed by release 2, which stored them, from the canonical JSON under its
        // version: a refactoring of the configuration must leave that JSON, or every stored job
        // would run again under a new key.
        let shared = [
            ("list_len", serde_json::json!(3)),
            ("summarizer", serde_json::json!("lstm")),
            ("actor_hidden", serde_json::json!([64, 64])),
            ("critic_lr", serde_json::json!(1e-3)),
            ("selection_epsilon", serde_json::json!(1.0)),
            ("selection_eps_end", serde_json::json!(0.01)),
            ("selection_eps_decay_steps", serde_json::json!(1500)),
        ];
        let key = |method: &str, env: &str, own: &[(&str, Value)]| {
            let overrides: Map<String, Value> = shared
                .iter()
                .chain(own)
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect();
            release_2_key(
                &JobSpec::resolve(
                    &crate::catalog::Catalog::builtin(),
                    method,
                    env,
                    0,
                    &overrides,
                )
                .unwrap(),
            )
        };
        assert_eq!(key("savo", "hopper-hard", &[]), "b66e3f947eb75952");
        let cem = [
            ("items", serde_json::json!(500)),
            ("cem_population", serde_json::json!(32)),
        ];
        assert_eq!(key("cem", "recsim", &cem), "1b88cdc52be3a443");
        let wolpertinger = [
            ("k_frac", serde_json::json!(0.1)),
            ("fixed_layout", serde_json::json!(true)),
        ];
        assert_eq!(
            key("wolpertinger", "mine", &wolpertinger),
            "24c96278be2af0f1"
        );
        // The keys that moved from fields to their methods' declarations, all changed: their
        // canonical order is still the fields' (computed before they moved).
        let moved: Map<String, Value> = [
            ("items", serde_json::json!(400)),
            ("k_frac", serde_json::json!(0.05)),
            ("sample_sigma", serde_json::json!(0.2)),
            ("cem_population", serde_json::json!(48)),
            ("cem_elites", serde_json::json!(5)),
            ("greedy_rho", serde_json::json!(0.2)),
            ("greedy_entropy", serde_json::json!(0.02)),
            ("greedy_samples", serde_json::json!(20)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let job = JobSpec::resolve(
            &crate::catalog::Catalog::builtin(),
            "wolpertinger",
            "recsim",
            0,
            &moved,
        )
        .unwrap();
        assert_eq!(release_2_key(&job), "ac836b314d74bba2");
        let job = JobSpec::resolve(
            &crate::catalog::Catalog::builtin(),
            "cem",
            "recsim",
            0,
            &moved,
        )
        .unwrap();
        assert_eq!(release_2_key(&job), "e18b43b451d7ce0e");
        // A declared float key given as an integer is the float: the default's job, and the
        // same key as the float spelled out.
        let given = |pairs: &[(&str, Value)]| -> String {
            let map = pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect();
            JobSpec::resolve(
                &crate::catalog::Catalog::builtin(),
                "wolpertinger",
                "recsim",
                0,
                &map,
            )
            .unwrap()
            .key()
        };
        let default = given(&[]);
        assert_eq!(given(&[("k_frac", serde_json::json!(0))]), default);
        assert_eq!(
            given(&[("sample_sigma", serde_json::json!(1))]),
            given(&[("sample_sigma", serde_json::json!(1.0))])
        );
        // A task's declared keys between fields that stayed (`init_add`, `probe_steps`).
        let landscape: Map<String, Value> = [
            ("list_len", serde_json::json!(3)),
            ("landscape_seed", serde_json::json!(4)),
            ("landscape_dim", serde_json::json!(6)),
            ("landscape_bumps", serde_json::json!(9)),
            ("probe_steps", serde_json::json!([1000])),
            ("probe_grid", serde_json::json!(21)),
            ("init_add", serde_json::json!(true)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let job = JobSpec::resolve(
            &crate::catalog::Catalog::builtin(),
            "savo",
            "landscape",
            0,
            &landscape,
        )
        .unwrap();
        assert_eq!(release_2_key(&job), "033291a6054ce467");
        let hard: Map<String, Value> = [
            ("probe_grid", serde_json::json!(11)),
            ("invalid_reward", serde_json::json!(-3.5)),
            ("task_seed", serde_json::json!(2)),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let job = JobSpec::resolve(
            &crate::catalog::Catalog::builtin(),
            "td3",
            "hopper-hard",
            0,
            &hard,
        )
        .unwrap();
        assert_eq!(release_2_key(&job), "034066383ad39216");
    }

    #[test]
    fn a_key_hashes_only_the_keys_its_job_reads() {
        let job = |method: &str, pairs: &[(&str, Value)]| {
            let map = pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect();
            JobSpec::resolve(
                &crate::catalog::Catalog::builtin(),
                method,
                "hopper-hard",
                0,
                &map,
            )
            .unwrap()
        };
        // SAVO's summary_lr, a RecSim key and a Mine World one: td3 on a Hard task reads none.
        let unread = [
            ("summary_lr", serde_json::json!(1e-3)),
            ("items", serde_json::json!(500)),
            ("shared_map", serde_json::json!(true)),
        ];
        let td3 = job("td3", &unread);
        assert_eq!(td3.key(), job("td3", &[]).key());
        assert_ne!(td3.key_under(1), td3.key(), "scheme 1 hashed them");
        // A key the job reads still counts: the task's own, SAVO's summary_lr for savo.
        let invalid = job("td3", &[("invalid_reward", serde_json::json!(-3.5))]);
        assert_ne!(invalid.key(), td3.key());
        let k3 = [("list_len", serde_json::json!(3))];
        let savo = job("savo", &[k3[0].clone(), unread[0].clone()]);
        assert_ne!(savo.key(), job("savo", &k3).key());
        // Pinned: scheme 2's canonical JSON of a job stored with unread keys.
        assert_eq!(
            job(
                "td3",
                &[
                    unread[0].clone(),
                    ("invalid_reward", serde_json::json!(-3.5))
                ]
            )
            .canonical_json(),
            r#"{"defaults":3,"method":"td3","env":"hopper-hard","seed":0,"config":{"invalid_reward":-3.5}}"#
        );
    }
}
