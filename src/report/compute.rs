//! Fig. 4d, compute versus K: for each method whose groups differ in `list_len` alone, the
//! final return, the wall time per 1K environment steps, the parameter count and the job's
//! own peak heap, against K. One figure per env.

use super::Figures;
use super::curves::{Group, by_env, groups_of, variants};
use super::stats::mean_ci;
use super::style::LineStyle;
use super::title::Title;
use crate::catalog::Catalog;
use crate::store::{CurvePoint, JobFinal};
use anyhow::Result;
use plotters::prelude::*;
use std::collections::HashMap;
use std::path::Path;

/// One method's values at one K: mean and 95% interval over its jobs.
#[derive(Debug, Clone, PartialEq)]
pub struct AtK {
    pub k: u64,
    /// (quantity, mean, low, high) for return, seconds per 1K steps, parameters, MiB.
    pub values: [(f64, f64, f64); 4],
}

const QUANTITIES: [&str; 4] = [
    "final return",
    "wall seconds per 1K env steps",
    "parameters",
    "job peak heap (MiB)",
];

fn estimate(values: &[f64]) -> (f64, f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let e = mean_ci(values, 0);
    (e.mean, e.low, e.high)
}

/// The Fig. 4d values of one set of K variants.
pub fn at_k(set: &[&Group], finals: &HashMap<String, JobFinal>) -> Vec<AtK> {
    set.iter()
        .map(|g| {
            let jobs: Vec<&JobFinal> = g
                .jobs
                .keys()
                .filter_map(|job| finals.get(job.key))
                .collect();
            let per_1k: Vec<f64> = jobs
                .iter()
                .filter_map(|j| {
                    j.env_steps
                        .map(|s| 1000.0 * j.wall_seconds / s.max(1) as f64)
                })
                .collect();
            let params: Vec<f64> = jobs
                .iter()
                .filter_map(|j| j.param_count)
                .map(|p| p as f64)
                .collect();
            let memory: Vec<f64> = jobs.iter().filter_map(|j| j.peak_job_mb).collect();
            AtK {
                k: g.setting("list_len").as_u64().unwrap_or(0),
                values: [
                    estimate(&g.finals()),
                    estimate(&per_1k),
                    estimate(&params),
                    estimate(&memory),
                ],
            }
        })
        .collect()
}

/// Writes `fig4d_compute_vs_k_{env}.svg` where some method was run at several K.
pub fn render(
    catalog: &Catalog,
    points: &[CurvePoint],
    finals: &HashMap<String, JobFinal>,
    out: &Path,
    figures: &mut Figures,
) -> Result<()> {
    let mut any = false;
    for (env, points) in by_env(points) {
        let groups = groups_of(catalog, &points);
        let sets = variants(&groups, "list_len");
        if sets.is_empty() {
            continue;
        }
        any = true;
        let lines: Vec<(String, LineStyle, Vec<AtK>)> = sets
            .iter()
            .map(|set| {
                let mut values = at_k(set, finals);
                values.sort_by_key(|v| v.k);
                (
                    set[0].method.clone(),
                    LineStyle::of_method(catalog, &set[0].method),
                    values,
                )
            })
            .collect();
        let path = out.join(format!("fig4d_compute_vs_k_{env}.svg"));
        draw(
            &path,
            &format!("Fig. 4d, {env}: compute versus K (mean, 95% CI over seeds)"),
            &lines,
        )?;
        let methods: Vec<&str> = lines.iter().map(|l| l.0.as_str()).collect();
        figures.drawn(
            path,
            QUANTITIES.len(),
            format!(
                "Four panels on {env}, each against K: {}; {} (mean, 95% CI over seeds).",
                QUANTITIES.join(", "),
                methods.join(", ")
            ),
        );
    }
    if !any {
        figures.skipped(
            "fig4d_compute_vs_k_{env}.svg",
            "needs groups of a method that differ in `list_len` alone",
        );
    }
    Ok(())
}

fn draw(path: &Path, title: &str, lines: &[(String, LineStyle, Vec<AtK>)]) -> Result<()> {
    let heading = Title::fit(title, 20.0, 1200);
    let root = SVGBackend::new(path, (1200, heading.height() + 380)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = heading.draw(&root)?;
    let k_max = lines
        .iter()
        .flat_map(|l| l.2.iter().map(|v| v.k))
        .max()
        .unwrap_or(1);
    for (q, area) in root.split_evenly((1, 4)).iter().enumerate() {
        let finite = |v: f64| v.is_finite().then_some(v);
        let lows = lines
            .iter()
            .flat_map(|l| l.2.iter().filter_map(|v| finite(v.values[q].1)));
        let highs = lines
            .iter()
            .flat_map(|l| l.2.iter().filter_map(|v| finite(v.values[q].2)));
        let lo = lows.fold(f64::INFINITY, f64::min);
        let hi = highs.fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
        let pad = ((hi - lo) * 0.1).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .caption(QUANTITIES[q], ("sans-serif", 14))
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5..k_max as f64 + 0.5, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("K (list length)")
            .x_labels(k_max as usize)
            .x_label_formatter(&super::ticks::integer)
            .y_label_formatter(&super::ticks::number)
            .draw()?;
        for (label, style, values) in lines {
            let drawn: Vec<&AtK> = values
                .iter()
                .filter(|v| v.values[q].0.is_finite())
                .collect();
            style.path(
                &mut chart,
                drawn.iter().map(|v| (v.k as f64, v.values[q].0)).collect(),
            )?;
            chart.draw_series(drawn.iter().map(|v| {
                let (_, low, high) = v.values[q];
                ErrorBar::new_vertical(
                    v.k as f64,
                    low,
                    v.values[q].0,
                    high,
                    style.color.filled(),
                    8,
                )
            }))?;
            if q == 0 {
                chart.draw_series(std::iter::once(Text::new(
                    label.clone(),
                    (0.6, hi + pad * 0.5),
                    ("sans-serif", 13).into_font().color(&style.color),
                )))?;
            }
        }
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn reads_time_parameters_and_memory_per_k() {
        let mut points = Vec::new();
        let mut finals = HashMap::new();
        for (key, k, r) in [("a", 1, 1.0), ("b", 3, 2.0), ("c", 3, 4.0), ("d", 5, 3.0)] {
            points.push(CurvePoint {
                job_key: key.into(),
                method: "savo".into(),
                env: "landscape".into(),
                seed: 0,
                config: json!({ "list_len": k }),
                step: 100,
                return_mean: r,
            });
            finals.insert(
                key.to_string(),
                JobFinal {
                    wall_seconds: 2.0 * k as f64,
                    env_steps: Some(1000),
                    param_count: Some(10 * k),
                    peak_job_mb: Some(k as f64),
                    ..JobFinal::default()
                },
            );
        }
        let refs: Vec<&CurvePoint> = points.iter().collect();
        let catalog = Catalog::builtin();
        let groups = groups_of(&catalog, &refs);
        let sets = variants(&groups, "list_len");
        let values = at_k(&sets[0], &finals);
        let k3 = values.iter().find(|v| v.k == 3).unwrap();
        assert_eq!(k3.values[0].0, 3.0);
        assert_eq!(k3.values[1].0, 6.0);
        assert_eq!(k3.values[2].0, 30.0);
        assert_eq!(k3.values[3].0, 3.0);
        let dir = tempfile::tempdir().unwrap();
        let mut figures = Figures::default();
        render(&catalog, &points, &finals, dir.path(), &mut figures).unwrap();
        assert_eq!(figures.names(), ["fig4d_compute_vs_k_landscape.svg"]);
    }
}
