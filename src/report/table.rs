//! The final-return table: per env and method (with its setting), the last evaluation's return
//! over seeds with a 95% bootstrap interval, the difference to TD3 with its interval, SAVO's
//! diagnostics (actor 0 alone, Q improvement) and the wall time per job. Markdown and CSV.

use super::curves::{Group, by_env, counterpart, groups_of};
use super::stats::{Estimate, difference_ci, mean_ci};
use crate::catalog::Catalog;
use crate::metrics;
use crate::store::{CurvePoint, JobFinal};
use anyhow::{Context, Result};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub env: String,
    pub label: String,
    pub seeds: usize,
    /// The step of the last evaluation (the largest among the group's jobs).
    pub step: u64,
    pub final_return: Estimate,
    /// mean(this) - mean(td3) in the same env, against the `td3` group with the same values of
    /// the keys the `td3` groups differ in (when there is exactly one).
    pub vs_reference: Option<Estimate>,
    /// Actor 0 alone (`return_actor0`), for methods that record it.
    pub actor0: Option<Estimate>,
    pub q_improvement: Option<Estimate>,
    pub wall_seconds: f64,
}

/// Every job of `group` that recorded `name` at its last evaluation: the values.
fn metric(group: &Group, finals: &HashMap<String, JobFinal>, name: &str) -> Option<Estimate> {
    let values: Vec<f64> = group
        .jobs
        .keys()
        .filter_map(|job| finals.get(job.key))
        .filter_map(|f| f.metrics.iter().find(|(n, _)| n == name).map(|(_, v)| *v))
        .collect();
    (values.len() == group.jobs.len() && !values.is_empty()).then(|| mean_ci(&values, 0))
}

/// The table's rows, env by env.
pub fn rows(
    catalog: &Catalog,
    points: &[CurvePoint],
    finals: &HashMap<String, JobFinal>,
    reference: &str,
) -> Vec<Row> {
    let mut rows = Vec::new();
    for (env, points) in by_env(points) {
        let groups = groups_of(catalog, &points);
        let theirs: Vec<&Group> = groups.iter().filter(|g| g.method == reference).collect();
        for group in &groups {
            // The reference's group that shares the settings the reference is swept over.
            let baseline = counterpart(group, &theirs).map(|g| g.finals());
            let values = group.finals();
            let wall: Vec<f64> = group
                .jobs
                .keys()
                .filter_map(|job| finals.get(job.key).map(|f| f.wall_seconds))
                .collect();
            rows.push(Row {
                env: env.to_string(),
                label: group.label.clone(),
                seeds: values.len(),
                step: group
                    .jobs
                    .values()
                    .filter_map(|c| c.keys().next_back().copied())
                    .max()
                    .unwrap_or(0),
                final_return: mean_ci(&values, 0),
                vs_reference: baseline
                    .as_ref()
                    .filter(|_| group.method != reference)
                    .map(|b| difference_ci(&values, b, 0)),
                actor0: metric(group, finals, &metrics::RETURN_VARIANT.named("actor0")),
                q_improvement: metric(group, finals, metrics::Q_IMPROVEMENT.name),
                wall_seconds: wall.iter().sum::<f64>() / wall.len().max(1) as f64,
            });
        }
    }
    rows
}

fn interval(e: &Estimate) -> String {
    format!("{:.3} [{:.3}, {:.3}]", e.mean, e.low, e.high)
}

fn optional(e: &Option<Estimate>) -> String {
    e.as_ref().map_or_else(|| "".to_string(), interval)
}

/// `final_returns.md` and `final_returns.csv` in `out`.
pub fn render(
    catalog: &Catalog,
    points: &[CurvePoint],
    finals: &HashMap<String, JobFinal>,
    reference: &str,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let rows = rows(catalog, points, finals, reference);
    let mut md = format!(
        "Final evaluation return: mean over seeds [95% percentile-bootstrap CI, 10K resamples]; \
         `vs {reference}` is the difference of means with its interval (seeds resampled per \
         method).\n\n\
         | env | method | seeds | step | final return | vs {reference} | actor 0 alone | Q improvement | wall s/job |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = format!(
        "env,method,seeds,step,return_mean,return_low,return_high,vs_{reference}_mean,\
         vs_{reference}_low,vs_{reference}_high,actor0_mean,q_improvement_mean,wall_seconds\n",
    );
    let parts = |e: &Option<Estimate>| {
        e.map_or_else(
            || ",,".to_string(),
            |e| format!("{},{},{}", e.mean, e.low, e.high),
        )
    };
    let mean = |e: &Option<Estimate>| e.map_or_else(String::new, |e| e.mean.to_string());
    for r in &rows {
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.0} |",
            r.env,
            r.label,
            r.seeds,
            r.step,
            interval(&r.final_return),
            optional(&r.vs_reference),
            optional(&r.actor0),
            optional(&r.q_improvement),
            r.wall_seconds
        )?;
        writeln!(
            csv,
            "{},\"{}\",{},{},{},{},{},{},{}",
            r.env,
            r.label.replace('"', "\"\""),
            r.seeds,
            r.step,
            parts(&Some(r.final_return)),
            parts(&r.vs_reference),
            mean(&r.actor0),
            mean(&r.q_improvement),
            r.wall_seconds
        )?;
    }
    let (md_path, csv_path) = (out.join("final_returns.md"), out.join("final_returns.csv"));
    std::fs::write(&md_path, md).with_context(|| format!("writing {}", md_path.display()))?;
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    Ok(vec![md_path, csv_path])
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn point(key: &str, method: &str, step: u64, r: f64) -> CurvePoint {
        CurvePoint {
            job_key: key.into(),
            method: method.into(),
            env: "landscape".into(),
            seed: 0,
            config: json!({"list_len": if method == "td3" { 1 } else { 3 }}),
            step,
            return_mean: r,
        }
    }

    #[test]
    fn rows_hold_final_returns_differences_to_td3_and_diagnostics() {
        let catalog = crate::catalog::Catalog::builtin();
        let mut points = Vec::new();
        for (i, r) in [1.0, 2.0, 3.0].into_iter().enumerate() {
            points.push(point(&format!("t{i}"), "td3", 0, 0.0));
            points.push(point(&format!("t{i}"), "td3", 10, r));
            points.push(point(&format!("s{i}"), "savo", 10, r + 10.0));
        }
        let finals: HashMap<String, JobFinal> = (0..3)
            .flat_map(|i| {
                let td3 = JobFinal {
                    wall_seconds: 2.0,
                    ..JobFinal::default()
                };
                let savo = JobFinal {
                    wall_seconds: 6.0,
                    metrics: vec![("return_actor0".into(), 5.0), ("q_improvement".into(), 0.5)],
                    ..JobFinal::default()
                };
                [(format!("t{i}"), td3), (format!("s{i}"), savo)]
            })
            .collect();
        let rows = rows(&catalog, &points, &finals, "td3");
        assert_eq!(rows.len(), 2);
        let (savo, td3) = (&rows[0], &rows[1]);
        assert_eq!((savo.label.as_str(), td3.label.as_str()), ("savo", "td3"));
        assert_eq!((td3.seeds, td3.step, td3.final_return.mean), (3, 10, 2.0));
        assert!(td3.vs_reference.is_none() && td3.actor0.is_none());
        let diff = savo.vs_reference.unwrap();
        assert_eq!(diff.mean, 10.0);
        assert!(diff.above_zero());
        assert_eq!(savo.actor0.unwrap().mean, 5.0);
        assert_eq!(savo.q_improvement.unwrap().mean, 0.5);
        assert_eq!((savo.wall_seconds, td3.wall_seconds), (6.0, 2.0));
        let dir = tempfile::tempdir().unwrap();
        let written = render(&catalog, &points, &finals, "td3", dir.path()).unwrap();
        let md = std::fs::read_to_string(&written[0]).unwrap();
        assert!(
            md.contains("| landscape | savo | 3 | 10 | 12.000 ["),
            "{md}"
        );
    }
}
