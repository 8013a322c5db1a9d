//! Helpers shared by the integration tests.

#![allow(dead_code)] // each test binary uses its own share of them

use rusqlite::Connection;
use savo::agent::{Agent, AgentContext, AgentError, QProbe};
use savo::catalog::Catalog;
use savo::checkpoint::{Checkpoint, CheckpointError};
use savo::config::Checked;
use savo::env::ActionSet;
use savo::nn::{Compute, DeviceKind};
use savo::train::{EvalRecord, JobSpec, Recorder, WriteBody, train};
use serde_json::{Map, Value, json};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `pairs` as a hyperparameter map, as a sweep file's table gives them.
pub fn overrides(pairs: &[(&str, Value)]) -> Map<String, Value> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

/// A JSON array of numbers.
pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// A job small enough for a test: 600 steps, evaluations at 0, 300 and 600 (4 episodes), a
/// 200-step warm-up, batch 32, 16-16 nets; `pairs` override any of it.
pub fn small_overrides(pairs: &[(&str, Value)]) -> Map<String, Value> {
    let mut map = overrides(&[
        ("total_steps", json!(600)),
        ("eval_every", json!(300)),
        ("warmup_steps", json!(200)),
        ("batch_size", json!(32)),
        ("eval_episodes", json!(4)),
        ("actor_hidden", json!([16, 16])),
        ("critic_hidden", json!([16, 16])),
    ]);
    map.extend(overrides(pairs));
    map
}

/// A sweep file of TD3 jobs that take well under a second each: `seeds` seeds on `pendulum`
/// and `landscape`, `total_steps` steps evaluated every 200 (2 episodes), 16-unit nets.
pub fn td3_sweep(name: &str, seeds: usize, total_steps: u64) -> String {
    format!(
        r#"
[sweep]
name = "{name}"
methods = ["td3"]
envs = ["pendulum", "landscape"]
seeds = {seeds}

[defaults]
total_steps = {total_steps}
eval_every = 200
warmup_steps = 100
batch_size = 32
eval_episodes = 2
actor_hidden = [16]
critic_hidden = [16]
"#
    )
}

/// An evaluation without its wall time (which differs between runs): step, return mean and
/// spread, metrics.
pub type Point = (u64, f64, f64, Vec<(String, f64)>);

/// What two runs of one job must share: every evaluation but its wall time.
pub fn points(records: &[EvalRecord]) -> Vec<Point> {
    records
        .iter()
        .map(|r| (r.step, r.return_mean, r.return_std, r.metrics.clone()))
        .collect()
}

/// Every evaluation of `job`.
pub fn curve(job: &JobSpec) -> Vec<EvalRecord> {
    curve_on(job, DeviceKind::Flex)
}

/// Every evaluation of `job` with its networks on `device`.
pub fn curve_on(job: &JobSpec, device: DeviceKind) -> Vec<EvalRecord> {
    let mut records = Vec::new();
    train(job, device, &mut records).unwrap();
    records
}

/// Records evaluations and probes; checkpoints and stops at `stop_at`, or resumes from
/// `resume`.
#[derive(Default)]
pub struct Stopping {
    pub key: String,
    pub evals: Vec<EvalRecord>,
    pub probes: Vec<(u64, String, Vec<f32>)>,
    pub stop_at: Option<u64>,
    pub resume: Option<Checkpoint>,
    pub saved: Option<Vec<u8>>,
}

impl Recorder for Stopping {
    fn eval(&mut self, record: EvalRecord) {
        self.evals.push(record);
    }
    fn probe(&mut self, step: u64, _obs: &[f32], probe: QProbe) {
        self.probes.push((step, probe.critic, probe.values));
    }
    fn stop_requested(&self) -> bool {
        self.saved.is_some()
    }
    fn resume(&mut self) -> Option<Checkpoint> {
        self.resume.take()
    }
    fn checkpoint_due(&mut self, step: u64, _stopping: bool) -> bool {
        self.stop_at.is_some_and(|at| step >= at) && self.saved.is_none()
    }
    fn save_checkpoint(&mut self, step: u64, write: &mut WriteBody) -> Result<(), CheckpointError> {
        let mut bytes = Vec::new();
        Checkpoint::write(&mut bytes, &self.key, step, write)?;
        self.saved = Some(bytes);
        Ok(())
    }
}

/// `savo-sweep ARGS` started in `cwd`, its output captured.
pub fn spawn(cwd: &Path, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_savo-sweep"))
        .args(args)
        .current_dir(cwd)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for `child`: its exit status, stdout and stderr.
pub fn wait(child: Child) -> (std::process::ExitStatus, String) {
    let out = child.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status, text)
}

/// Waits for `child`, asserting success; its stdout and stderr.
pub fn finish(child: Child) -> String {
    let (status, text) = wait(child);
    assert!(status.success(), "{text}");
    text
}

/// The one value `sql` selects from `db`.
pub fn query<T: rusqlite::types::FromSql>(db: &Path, sql: &str) -> T {
    Connection::open(db)
        .unwrap()
        .query_row(sql, [], |r| r.get(0))
        .unwrap()
}

/// Every job's evaluations, in key and step order.
pub fn curves(db: &Path) -> Vec<(String, i64, f64)> {
    let conn = Connection::open(db).unwrap();
    let mut stmt = conn
        .prepare("SELECT job_key, step, return_mean FROM evals ORDER BY job_key, step")
        .unwrap();
    stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap()
}

/// Everything the jobs of `db` recorded but wall times: evaluations with their return spread,
/// every metric and every probe, in key and step order, each value to the last bit.
pub fn results(db: &Path) -> Vec<String> {
    let conn = Connection::open(db).unwrap();
    let rows = |sql: &str| -> Vec<String> {
        let mut stmt = conn.prepare(sql).unwrap();
        stmt.query_map([], |r| {
            Ok(format!(
                "{} {} {} {:?} {:?}",
                r.get::<_, String>(0)?,
                r.get::<_, i64>(1)?,
                r.get::<_, String>(2)?,
                r.get::<_, f64>(3)?,
                r.get::<_, Option<f64>>(4)?,
            ))
        })
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap()
    };
    [
        "SELECT job_key, step, 'return', return_mean, return_std FROM evals
         ORDER BY job_key, step",
        "SELECT job_key, step, name, value, NULL FROM eval_metrics ORDER BY job_key, step, name",
        "SELECT job_key, step, critic || ' ' || q_values, grid, baseline FROM q_probes
         ORDER BY job_key, step, critic",
    ]
    .into_iter()
    .flat_map(rows)
    .collect()
}

/// Polls `found` every `every` until it gives a value, failing after two minutes (`what` says
/// what never came).
pub fn poll<T>(what: &str, every: Duration, mut found: impl FnMut() -> Option<T>) -> T {
    let started = Instant::now();
    loop {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "{what}: never came"
        );
        std::thread::sleep(every);
        if let Some(value) = found() {
            return value;
        }
    }
}

/// Every file below `dir` whose name ends in `.EXT`, in no particular order.
pub fn files_under(dir: &Path, ext: &str) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(dir) = todo.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                todo.push(path);
            } else if path.extension().is_some_and(|e| e == ext) {
                out.push(path);
            }
        }
    }
    out
}

/// Says in the test output that a test could not run its check, and why: written to stderr
/// directly, which the test harness does not capture (it captures `eprintln!`), so the line
/// shows although the test passes.
pub fn skipped(test: &str, why: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {why}");
}

/// `method` for observations of `obs_dim` and actions of `act_dim` floats (items of `set` on a
/// discrete task), its networks on `device`, seed 7.
pub fn agent_on(
    method: &str,
    config: &Checked,
    (obs_dim, act_dim): (usize, usize),
    set: Option<Arc<ActionSet>>,
    device: DeviceKind,
) -> Result<Box<dyn Agent>, AgentError> {
    Catalog::builtin().agent(
        method,
        AgentContext {
            config,
            obs_dim,
            act_dim,
            compute: Compute::new(device).unwrap(),
            seed: 7,
            action_set: set,
        },
    )
}

/// 40 items in [-1, 1]^2.
pub fn items() -> Arc<ActionSet> {
    let reps: Vec<f32> = (0..40 * 2)
        .map(|i| ((i * 53 % 41) as f32 / 20.0) - 1.0)
        .collect();
    Arc::new(ActionSet::new(reps, 2))
}
