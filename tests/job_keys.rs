//! A job's key hashes only the hyperparameters its method and its task read
//! (`Catalog::reads_key`: the run keys, the TD3 base, and their own), so that jobs that compute
//! the same thing share one key. That is safe only if the keys left out really change
//! nothing, which is tested here: every method on a continuous and a discrete task, and td3 on
//! the first task of every family (and RecSim, a Hard task, and SAVO's authors' settings),
//! run once as they are and once with every key they do not read set to another value, must
//! give the same key, evaluations and metrics.

mod common;

use common::{curve, points, small_overrides};
use savo::agent::AgentError;
use savo::catalog::Catalog;
use savo::config::Key;
use savo::train::{JobSpec, ResolveError};
use serde_json::{Map, Value, json};

/// Another value of `key` than its default that its check accepts, from candidates of its
/// kind (an enum's other names from its meaning, where it lists them quoted).
fn other_value(key: &Key) -> Value {
    let default = (key.default)();
    let candidates: Vec<Value> = match key.kind() {
        "bool" => vec![json!(!default.as_bool().unwrap())],
        "integer" => {
            let d = default.as_u64().unwrap();
            vec![json!(d + 1), json!(2 * d), json!(2), json!(1)]
        }
        "number" => {
            let d = default.as_f64().unwrap();
            vec![json!(d * 2.0), json!(0.5), json!(0.25), json!(d + 1.0)]
        }
        "list" => vec![json!([8]), json!([8, 8])],
        "string" => vec![json!("unread")],
        _ => key
            .meaning
            .split('"')
            .skip(1)
            .step_by(2)
            .map(|name| json!(name))
            .collect(),
    };
    candidates
        .into_iter()
        .find(|v| *v != default && (key.check)(v).is_ok())
        .unwrap_or_else(|| panic!("no other value of `{}` found to try", key.name))
}

/// The key an error of resolving a job is about, where it names one.
fn refused_key(error: &ResolveError) -> Option<String> {
    match error {
        ResolveError::Config(e) => Some(e.key().to_string()),
        ResolveError::Method(AgentError::Invalid { refusal, .. }) => {
            refusal.key.map(str::to_string)
        }
        _ => None,
    }
}

/// `job` with every key it does not read set to another value, less those that its method or
/// task refuses at another value (a job that could not exist), and the keys set.
fn with_unread_keys_changed(
    method: &str,
    env: &str,
    base: &Map<String, Value>,
) -> (JobSpec, Vec<String>) {
    let catalog = Catalog::builtin();
    let schema = catalog.schema();
    let mut changed: Map<String, Value> = schema
        .keys()
        .iter()
        .filter(|k| !catalog.reads_key(method, env, k.name) && !base.contains_key(k.name))
        .map(|k| (k.name.to_string(), other_value(k)))
        .collect();
    loop {
        let mut overrides = base.clone();
        overrides.extend(changed.clone());
        match JobSpec::resolve(&Catalog::builtin(), method, env, 0, &overrides) {
            Ok(job) => return (job, changed.keys().cloned().collect()),
            Err(e) => {
                let key = refused_key(&e)
                    .filter(|k| changed.contains_key(k))
                    .unwrap_or_else(|| panic!("{method} on {env}: {e}"));
                changed.remove(&key);
            }
        }
    }
}

/// The authors' settings that the evidence sweeps run SAVO in (their exploration, init,
/// actor LayerNorm and "add" init), where the keys left out meet other code paths.
fn authors(base: &Map<String, Value>) -> Map<String, Value> {
    let mut base = base.clone();
    base.extend(
        [
            ("noise", json!("ou")),
            ("ou_scale", json!("increment")),
            ("init", json!("orthogonal")),
            ("actor_final_norm", json!(true)),
            ("init_add", json!(true)),
        ]
        .map(|(k, v)| (k.to_string(), v)),
    );
    base
}

#[test]
fn keys_a_job_does_not_read_change_neither_its_key_nor_its_numbers() {
    let families: Vec<&str> = savo::env::families().map(|f| f[0].name).collect();
    let mut jobs = Vec::new();
    for method in Catalog::builtin().methods().names() {
        let k = if method == "td3" { 1 } else { 3 };
        let base = small_overrides(&[
            ("list_len", json!(k)),
            ("total_steps", json!(400)),
            ("eval_every", json!(200)),
            ("eval_episodes", json!(2)),
            ("items", json!(300)),
        ]);
        let envs = match method {
            "td3" => families.clone(),
            "savo" => vec!["landscape", "mine", "recsim", "invertedpendulum-hard"],
            _ => vec!["landscape", "mine", "recsim"],
        };
        for env in envs {
            jobs.push((method, env, base.clone()));
            if ["savo", "savo-no-link"].contains(&method) && env != "recsim" {
                jobs.push((method, env, authors(&base)));
            }
        }
    }
    let mut ran = 0;
    for (method, env, base) in jobs {
        let Ok(job) = JobSpec::resolve(&Catalog::builtin(), method, env, 0, &base) else {
            continue; // a method that does not run on this kind of task, or in these settings
        };
        let (changed, keys) = with_unread_keys_changed(method, env, &base);
        assert!(
            keys.len() >= 10,
            "{method} on {env}: only {keys:?} changed; the test would prove little"
        );
        // What the scheme says (both keys leave the changed keys out); the numbers below are
        // the evidence that it may.
        assert_eq!(job.key(), changed.key(), "{method} on {env}: {keys:?}");
        assert_eq!(
            points(&curve(&job)),
            points(&curve(&changed)),
            "{method} on {env} computes otherwise with {keys:?} changed: one of them is read \
             but not declared (its method's `shared_keys` or `keys`, or its task's `keys`)"
        );
        ran += 1;
    }
    assert!(ran >= 30, "only {ran} jobs compared");
}
