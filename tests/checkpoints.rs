//! Checkpoints inside a job: a job stopped at any step and resumed from its checkpoint gives
//! the curve of an uninterrupted run, bit for bit, for every method and every task family.

mod common;

use common::{Stopping, finish, points, query, results, small_overrides, spawn};
use rand::{Rng, SeedableRng};
use rusqlite::{Connection, OpenFlags};
use savo::catalog::Catalog;
use savo::checkpoint::{self, Checkpoint};
use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, Trained, train};
use serde_json::json;
use std::path::Path;
use std::time::Duration;

/// Runs `job` whole, then stopped at `stop_at` and resumed, and checks both give one curve.
fn resumes_exactly(job: &JobSpec, stop_at: u64) {
    let mut whole = Stopping::default();
    train(job, DeviceKind::Flex, &mut whole).unwrap();

    let mut first = Stopping {
        key: job.key(),
        stop_at: Some(stop_at),
        ..Stopping::default()
    };
    let Trained::Stopped { step: stopped } = train(job, DeviceKind::Flex, &mut first).unwrap()
    else {
        panic!("{} on {}: not stopped", job.method, job.env);
    };
    let checkpoint = Checkpoint::from_bytes(first.saved.as_ref().unwrap()).unwrap();
    let step = checkpoint.step;
    assert!(step >= stop_at && stopped >= step && stopped < job.config.total_steps);

    let mut second = Stopping {
        resume: Some(checkpoint),
        ..Stopping::default()
    };
    train(job, DeviceKind::Flex, &mut second).unwrap();
    // As the store does: what the first attempt recorded after its checkpoint is dropped.
    let mut resumed: Vec<EvalRecord> = first.evals.into_iter().filter(|r| r.step <= step).collect();
    resumed.extend(second.evals);
    let label = format!("{} on {}", job.method, job.env);
    assert_eq!(points(&resumed), points(&whole.evals), "{label}");
    let mut probes: Vec<_> = first.probes.into_iter().filter(|p| p.0 <= step).collect();
    probes.extend(second.probes);
    assert_eq!(probes, whole.probes, "{label}");
}

fn job(method: &str, env: &str, extra: &[(&str, serde_json::Value)]) -> JobSpec {
    let mut pairs = vec![
        ("list_len", json!(if method == "td3" { 1 } else { 3 })),
        ("num_envs", json!(2)),
        ("items", json!(200)),
        ("probe_steps", json!([300, 600])),
    ];
    pairs.extend_from_slice(extra);
    JobSpec::resolve(
        &Catalog::builtin(),
        method,
        env,
        3,
        &small_overrides(&pairs),
    )
    .unwrap()
}

#[test]
fn every_method_resumes_bit_for_bit_mid_training() {
    // Stopped after the warm-up, between evaluations, with updates done and episodes open.
    for method in Catalog::builtin().methods().names() {
        resumes_exactly(&job(method, "pendulum", &[]), 437);
    }
}

#[test]
fn every_task_family_resumes_bit_for_bit() {
    let mut jobs = vec![
        ("savo", "landscape"),
        ("td3", "hopper"),
        ("savo", "hopper-hard"),
        ("savo", "ant"),
        ("td3", "humanoid"),
        ("savo", "mine"),
        ("wolpertinger", "recsim"),
        ("savo", "recsim"),
    ];
    // A family none of those covers (a new one) resumes with its first task.
    for family in savo::env::families() {
        if !jobs
            .iter()
            .any(|(_, env)| family.iter().any(|e| e.name == *env))
        {
            jobs.push(("savo", family[0].name));
        }
    }
    for (method, env) in jobs {
        resumes_exactly(&job(method, env, &[]), 437);
    }
}

#[test]
fn ou_noise_the_authors_options_and_flushed_denormals_resume_too() {
    let extra = [
        ("noise", json!("ou")),
        ("init", json!("orthogonal")),
        ("actor_final_norm", json!(true)),
        ("shared_summarizer", json!(true)),
        ("flush_denormals", json!(true)),
    ];
    resumes_exactly(&job("savo", "pendulum", &extra), 251);
}

#[test]
fn td3_resumes_its_acting_copies_as_they_were() {
    // The one update at step 700 trains the critic only; the checkpoint at 750 falls between it
    // and the probe at 800, which must read the same acting copies either way.
    let extra = [
        ("total_steps", json!(1000)),
        ("eval_every", json!(100)),
        ("update_every", json!(500)),
        ("updates_per_phase", json!(1)),
        ("probe_steps", json!([800, 900])),
    ];
    resumes_exactly(&job("td3", "pendulum", &extra), 750);
}

#[test]
fn a_checkpoint_of_another_job_is_refused() {
    let a = job("td3", "pendulum", &[]);
    let b = job("td3", "pendulum", &[("gamma", json!(0.9))]);
    let mut first = Stopping {
        key: a.key(),
        stop_at: Some(300),
        ..Stopping::default()
    };
    let stopped = train(&a, DeviceKind::Flex, &mut first).unwrap();
    assert!(matches!(stopped, Trained::Stopped { .. }), "{stopped:?}");
    let mut other = Stopping {
        resume: Some(Checkpoint::from_bytes(first.saved.as_ref().unwrap()).unwrap()),
        ..Stopping::default()
    };
    let err = train(&b, DeviceKind::Flex, &mut other)
        .unwrap_err()
        .to_string();
    assert!(err.contains("not") && err.contains(&b.key()), "{err}");
}

/// td3 and savo on pendulum and hopper, long enough to be killed in the middle; a checkpoint
/// every 150 env steps.
const KILLED: &str = r#"
[sweep]
name = "killed"
methods = ["td3", "savo"]
envs = ["pendulum", "hopper"]
seeds = 1

[defaults]
total_steps = 3000
eval_every = 250
warmup_steps = 500
batch_size = 32
eval_episodes = 2
actor_hidden = [32, 32]
critic_hidden = [32, 32]
probe_steps = [1000, 3000]

[method.savo]
list_len = 3
"#;

#[test]
fn a_job_killed_at_a_random_step_resumes_from_its_checkpoint_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("killed.toml"), KILLED).unwrap();
    let run = |db: &str, filter: &str, extra: &[&str]| {
        let mut args = vec!["run", "killed.toml", "--db", db, "--quiet", "--jobs", "1"];
        args.extend(["--filter", filter, "--checkpoint-every", "150"]);
        args.extend(extra);
        spawn(cwd, &args)
    };
    finish(spawn(
        cwd,
        &[
            "run",
            "killed.toml",
            "--db",
            "clean.sqlite",
            "--quiet",
            "--jobs",
            "2",
        ],
    ));
    // Where each job is killed: past the warm-up, before its end; the seed is printed so that
    // a failure can be replayed.
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let db = cwd.join("killed.sqlite");
    for (method, env) in [
        ("td3", "pendulum"),
        ("savo", "pendulum"),
        ("td3", "hopper"),
        ("savo", "hopper"),
    ] {
        let filter = format!("method={method},env={env}");
        let label = format!("{method} on {env} (kill seed {seed})");
        let after = rng.random_range(600..2000u64);
        let mut first = run("killed.sqlite", &filter, &[]);
        let key = wait_for_checkpoint(
            &db,
            &cwd.join("killed.checkpoints"),
            (method, env),
            after,
            &label,
        );
        first.kill().unwrap();
        first.wait().unwrap();
        let checkpoint =
            Checkpoint::peek(&checkpoint::path_of(&cwd.join("killed.checkpoints"), &key))
                .unwrap()
                .expect("a checkpoint survives the kill");
        assert!(checkpoint.1 > after - 150, "{label}: {checkpoint:?}");
        // `status` names the step the dead run's job will resume from.
        let text = finish(spawn(cwd, &["--db", "killed.sqlite", "status"]));
        assert!(
            text.contains(&format!("checkpoint at step {}", checkpoint.1)),
            "{label}: {text}"
        );
        // The next run (past the lease) resumes the job from its checkpoint.
        std::thread::sleep(Duration::from_millis(600));
        let text = finish(run("killed.sqlite", &filter, &["--lease", "0.5"]));
        assert!(text.contains("1 job(s) resumed"), "{label}: {text}");
        let resumed: i64 = query(
            &db,
            &format!("SELECT resumed_from FROM attempts WHERE job_key = '{key}' AND attempt = 2"),
        );
        assert_eq!(resumed as u64, checkpoint.1, "{label}");
        assert!(
            !checkpoint::path_of(&cwd.join("killed.checkpoints"), &key).exists(),
            "{label}: a done job's checkpoint is removed"
        );
    }
    assert_eq!(results(&db), results(&cwd.join("clean.sqlite")));
}

/// Waits until the job of `method` on `env` in `db` has stored an evaluation past env step
/// `after` and has a checkpoint in `dir`; its key.
fn wait_for_checkpoint(
    db: &Path,
    dir: &Path,
    (method, env): (&str, &str),
    after: u64,
    label: &str,
) -> String {
    common::poll(label, Duration::from_millis(5), || {
        let conn = Connection::open_with_flags(db, OpenFlags::SQLITE_OPEN_READ_ONLY).ok()?;
        let (key, done): (String, i64) = conn
            .query_row(
                "SELECT j.job_key, j.status = 'done' FROM jobs j JOIN evals e USING (job_key)
                 WHERE j.method = ?1 AND j.env = ?2 AND e.step > ?3 LIMIT 1",
                rusqlite::params![method, env, after as i64],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .ok()?;
        assert_eq!(
            done, 0,
            "{label}: the job ended before the kill; make it longer"
        );
        checkpoint::path_of(dir, &key).exists().then_some(key)
    })
}

#[test]
fn timed_checkpoints_of_done_jobs_stay_with_keep_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    std::fs::write(cwd.join("s.toml"), common::td3_sweep("timed", 1, 1500)).unwrap();
    // Checkpoints by wall time only (every 30 ms), kept once the jobs are done.
    finish(spawn(
        cwd,
        &[
            "run",
            "s.toml",
            "--db",
            "t.sqlite",
            "--quiet",
            "--checkpoint-minutes",
            "0.0005",
            "--keep-checkpoints",
        ],
    ));
    let keys = checkpoint::keys_in(&cwd.join("t.checkpoints"));
    assert_eq!(keys.len(), 2, "{keys:?}");
    for key in keys {
        let path = checkpoint::path_of(&cwd.join("t.checkpoints"), &key);
        let (owner, step) = Checkpoint::peek(&path).unwrap().unwrap();
        assert_eq!(owner, key);
        assert!(step > 0 && step < 1500, "{step}");
    }
}
