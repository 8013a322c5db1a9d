//! The metric registry (`src/metrics.rs`) is the whole truth: every metric any method or task
//! stores is declared there, every declaration is stored by some job, and the book's metric
//! reference (`docs/reference/metrics.md`) is `savo-sweep metrics --markdown`.

mod common;

use common::{curve, finish, small_overrides, spawn};
use savo::catalog::Catalog;
use savo::metrics::Writers;
use savo::train::JobSpec;
use serde_json::json;
use std::collections::BTreeSet;
use std::path::Path;

/// Every method on a continuous and a discrete task (where it runs), td3 on the first task of
/// every family of tasks (`env::families`), so that a new family's metrics are seen too, and
/// savo on a task with invalid regions (what its list's proposals do there), its summarizers
/// on an optimizer of their own.
fn jobs() -> Vec<JobSpec> {
    let families: Vec<&str> = savo::env::families().map(|f| f[0].name).collect();
    let mut jobs = Vec::new();
    for method in Catalog::builtin().methods().names() {
        let k = if method == "td3" { 1 } else { 3 };
        let mut overrides = small_overrides(&[("list_len", json!(k)), ("items", json!(300))]);
        if method == "savo" {
            // Summarizers with optimizers of their own record their gradient norms.
            overrides.insert("summary_lr".into(), json!(5e-4));
        }
        let envs: Vec<&str> = match method {
            "td3" => families.clone(),
            "savo" => vec!["landscape", "mine", "invertedpendulum-hard"],
            _ => vec!["landscape", "mine"],
        };
        for env in envs {
            if let Ok(job) = JobSpec::resolve(&Catalog::builtin(), method, env, 0, &overrides) {
                jobs.push(job);
            }
        }
    }
    jobs
}

#[test]
fn every_stored_metric_is_declared_and_every_declaration_is_stored() {
    let jobs = jobs();
    let stored: Vec<(String, String, BTreeSet<String>)> = std::thread::scope(|scope| {
        let handles: Vec<_> = jobs
            .chunks(jobs.len().div_ceil(2))
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|job| {
                            let names = curve(job)
                                .into_iter()
                                .flat_map(|r| r.metrics.into_iter().map(|(name, _)| name))
                                .collect();
                            (job.method.clone(), job.env.clone(), names)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    let mut written = BTreeSet::new();
    for (method, env, names) in &stored {
        let job = format!("{method} on {env}");
        // What the job's method and task say they write, beside the trainer's own.
        let method_writes = Catalog::builtin().method(method).unwrap().metrics.iter();
        let env_writes = Catalog::builtin().task(env).unwrap().metrics.iter();
        let declared: Vec<&str> = method_writes
            .flat_map(|group| group.iter())
            .chain(env_writes)
            .map(|w| w.metric.name)
            .collect();
        for name in names {
            let metric = Catalog::builtin()
                .metric(name)
                .unwrap_or_else(|| panic!("{job} stores `{name}`, which no declaration names"));
            assert!(
                metric.writers == Writers::EveryJob || declared.contains(&metric.name),
                "{job} stores `{name}`, which neither `{method}`'s nor `{env}`'s entry lists in `metrics`"
            );
            written.insert(metric.name);
        }
    }
    for (metric, writers) in Catalog::builtin().metrics() {
        assert!(!writers.is_empty(), "nobody writes `{}`", metric.name);
        assert!(
            written.contains(metric.name),
            "no job stored `{}`: a stale declaration, or a job missing from this test",
            metric.display_name()
        );
    }
}

#[test]
fn the_reference_page_holds_the_registrys_markdown() {
    let dir = tempfile::tempdir().unwrap();
    let listing = finish(spawn(dir.path(), &["metrics"]));
    assert!(listing.contains("chosen_share_<i>"), "{listing}");
    let table = finish(spawn(dir.path(), &["metrics", "--markdown"]));
    let page = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/reference/metrics.md"),
    )
    .unwrap();
    assert!(
        page.contains(&table),
        "docs/reference/metrics.md is stale: run `savo-sweep docs`"
    );
}
