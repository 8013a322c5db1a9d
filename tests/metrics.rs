//! The metric registry (`src/metrics.rs`) is the whole truth: every metric any method or task
//! stores is declared there, every declaration is stored by some job, and the book's metric
//! reference (`docs/reference/metrics.md`) is `savo-sweep metrics --markdown`.

mod common;

use common::{curve, finish, small_overrides, spawn};
use savo::metrics::{self, REGISTRY};
use savo::train::JobSpec;
use serde_json::json;
use std::collections::BTreeSet;
use std::path::Path;

/// Every method on a continuous and a discrete task (where it runs), and td3 on the tasks
/// whose metrics the first two lack.
fn jobs() -> Vec<JobSpec> {
    let mut jobs = Vec::new();
    for method in savo::agent::names() {
        let k = if method == "td3" { 1 } else { 3 };
        let overrides = small_overrides(&[("list_len", json!(k)), ("items", json!(300))]);
        for env in ["landscape", "mine", "recsim", "hopper-hard"] {
            let runs_here = match env {
                "landscape" | "mine" => true,
                _ => method == "td3",
            };
            if let (true, Ok(job)) = (runs_here, JobSpec::resolve(method, env, 0, &overrides)) {
                jobs.push(job);
            }
        }
    }
    jobs
}

#[test]
fn every_stored_metric_is_declared_and_every_declaration_is_stored() {
    let jobs = jobs();
    let stored: Vec<(String, BTreeSet<String>)> = std::thread::scope(|scope| {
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
                            (format!("{} on {}", job.method, job.env), names)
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
    for (job, names) in &stored {
        for name in names {
            let metric = metrics::lookup(name)
                .unwrap_or_else(|| panic!("{job} stores `{name}`, which src/metrics.rs lacks"));
            written.insert(metric.name);
        }
    }
    for metric in REGISTRY {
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
