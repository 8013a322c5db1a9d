//! Q-landscapes (the paper's Figs. 3, 10, 11): at a probe state, each critic Q_0 .. Q_{K-1}
//! over a grid of the first two action dimensions (the others at a_0), with the proposals
//! a_i marked and, on Q_i, the region below its baseline max_{j<i} Qbar(s, a_j) shaded (the
//! pruned target keeps the baseline there); last, the primary critic with every a_i.

use super::Figures;
use super::curves::{Group, JobId, groups_of, layout, primary};
use super::title::Title;
use crate::catalog::Catalog;
use crate::store::{CurvePoint, ProbeRow};
use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

/// Writes `q_landscape_{env}_{method}.svg` for each env's Fig. 2 group of every method whose
/// jobs recorded probes: its lowest seed at its last probe step.
pub fn render(
    catalog: &Catalog,
    probes: &[ProbeRow],
    out: &Path,
    figures: &mut Figures,
) -> Result<()> {
    if probes.is_empty() {
        figures.skipped(
            "q_landscape_{env}_{method}.svg",
            "no job recorded Q-landscape probes (set probe_steps on a SAVO job)",
        );
        return Ok(());
    }
    // Group the probed jobs as the curves are grouped, so that the figure shows each method's
    // main setting; a probe row stands in for a curve point.
    let points: Vec<CurvePoint> = probes
        .iter()
        .map(|p| CurvePoint {
            job_key: p.job_key.clone(),
            method: p.method.clone(),
            env: p.env.clone(),
            seed: p.seed,
            config: p.config.clone(),
            step: p.step,
            return_mean: 0.0,
        })
        .collect();
    let mut by_env: BTreeMap<&str, Vec<&CurvePoint>> = BTreeMap::new();
    for p in &points {
        by_env.entry(p.env.as_str()).or_default().push(p);
    }
    for (env, points) in by_env {
        let groups = groups_of(catalog, &points);
        for group in primary(&groups) {
            let job = lowest_seed(group, probes);
            let last = probes
                .iter()
                .filter(|p| p.job_key == job)
                .map(|p| p.step)
                .max()
                .unwrap_or(0);
            let mut critics: Vec<&ProbeRow> = probes
                .iter()
                .filter(|p| p.job_key == job && p.step == last)
                .collect();
            critics.sort_by_key(|p| p.critic.trim_start_matches('q').parse::<usize>().ok());
            let path = out.join(format!("q_landscape_{env}_{}.svg", group.method));
            let seed = critics[0].seed;
            let title = format!("{env}, {} (seed {seed}) at step {last}", group.label);
            let panels = draw(&path, &title, &critics)?;
            figures.drawn(
                path,
                panels,
                format!(
                    "{title}: each critic's Q over the action space, with the list's \
                     proposals marked."
                ),
            );
        }
    }
    Ok(())
}

fn lowest_seed(group: &Group, probes: &[ProbeRow]) -> String {
    probes
        .iter()
        .filter(|p| group.jobs.contains_key(&JobId::new(p.seed, &p.job_key)))
        .min_by_key(|p| p.seed)
        .map(|p| p.job_key.clone())
        .unwrap_or_default()
}

/// The grid coordinate of index `i` of `grid` points over [-1, 1].
fn axis(i: usize, grid: usize) -> f64 {
    -1.0 + 2.0 * i as f64 / (grid - 1).max(1) as f64
}

/// Draws the landscapes of `critics` in `path`; returns how many panels it drew.
fn draw(path: &Path, title: &str, critics: &[&ProbeRow]) -> Result<usize> {
    // One panel per critic, and the primary critic again with every proposal.
    let mut panels: Vec<(String, &ProbeRow, Vec<usize>)> = critics
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let name = if i == 0 {
                "Q_0 (primary Q1) with a_0".to_string()
            } else {
                format!("Q_{i} with a_0..a_{i}")
            };
            (name, *p, (0..=i).collect())
        })
        .collect();
    let k = critics[0].proposals.len();
    if critics.len() > 1 || k > 1 {
        panels.push((
            "Q_0 with every a_i".into(),
            critics[0],
            (0..k.max(1)).collect(),
        ));
    }
    let (cols, rows) = layout(panels.len());
    let heading = Title::fit(title, 20.0, 380 * cols as u32);
    let size = (380 * cols as u32, 360 * rows as u32 + heading.height());
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let root = heading.draw(&root)?;
    for (area, (name, probe, shown)) in root.split_evenly((rows, cols)).iter().zip(&panels) {
        if probe.dims == 2 {
            heatmap(area, name, probe, shown)?;
        } else {
            line(area, name, probe, shown)?;
        }
    }
    root.present()?;
    Ok(panels.len())
}

fn range(values: &[f64]) -> (f64, f64) {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if lo.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (lo.min(0.0), lo.max(0.0) + 1.0)
    }
}

fn heatmap(
    area: &DrawingArea<SVGBackend, Shift>,
    name: &str,
    probe: &ProbeRow,
    shown: &[usize],
) -> Result<()> {
    let (lo, hi) = range(&probe.values);
    let caption = match probe.baseline {
        Some(b) => format!("{name}; pale: below baseline {b:.2}"),
        None => format!("{name} [{lo:.2}, {hi:.2}]"),
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 13))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(36)
        .build_cartesian_2d(-1.0..1.0, -1.0..1.0)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("action dim 0")
        .y_desc("action dim 1")
        .x_labels(5)
        .y_labels(5)
        .x_label_formatter(&super::ticks::number)
        .y_label_formatter(&super::ticks::number)
        .draw()?;
    let g = probe.grid;
    let half = 1.0 / (g - 1).max(1) as f64;
    chart.draw_series(probe.values.iter().enumerate().map(|(p, v)| {
        let (x, y) = (axis(p / g, g), axis(p % g, g));
        let color = ViridisRGB::get_color_normalized(*v, lo, hi);
        let pruned = probe.baseline.is_some_and(|b| *v < b);
        let style = if pruned {
            color.mix(0.35).filled()
        } else {
            color.filled()
        };
        Rectangle::new([(x - half, y - half), (x + half, y + half)], style)
    }))?;
    proposals(&mut chart, probe, shown)?;
    Ok(())
}

fn line(
    area: &DrawingArea<SVGBackend, Shift>,
    name: &str,
    probe: &ProbeRow,
    shown: &[usize],
) -> Result<()> {
    let (lo, hi) = range(&probe.values);
    let mut chart = ChartBuilder::on(area)
        .caption(name, ("sans-serif", 13))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(48)
        .build_cartesian_2d(-1.0..1.0, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc("action dim 0")
        .x_label_formatter(&super::ticks::number)
        .y_label_formatter(&super::ticks::number)
        .draw()?;
    let g = probe.grid;
    chart.draw_series(LineSeries::new(
        probe
            .values
            .iter()
            .enumerate()
            .map(|(i, v)| (axis(i, g), *v)),
        BLUE.stroke_width(2),
    ))?;
    if let Some(b) = probe.baseline {
        chart.draw_series(DashedLineSeries::new(
            [(-1.0, b), (1.0, b)],
            6,
            4,
            BLACK.stroke_width(1),
        ))?;
    }
    for &i in shown {
        if let Some(a) = probe.proposals.get(i) {
            let x = a[0].clamp(-1.0, 1.0);
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(x, lo), (x, hi)],
                RED.stroke_width(1),
            )))?;
        }
    }
    Ok(())
}

/// Marks a_i as a labelled cross (the newest in red, earlier ones in white).
fn proposals(
    chart: &mut ChartContext<
        '_,
        SVGBackend,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    probe: &ProbeRow,
    shown: &[usize],
) -> Result<()> {
    let newest = shown.last().copied();
    for &i in shown {
        let Some(a) = probe.proposals.get(i) else {
            continue;
        };
        let (x, y) = (
            a[0].clamp(-1.0, 1.0),
            a.get(1).copied().unwrap_or(0.0).clamp(-1.0, 1.0),
        );
        let color = if Some(i) == newest && shown.len() > 1 {
            RED
        } else {
            WHITE
        };
        chart.draw_series(std::iter::once(Cross::new(
            (x, y),
            6,
            color.stroke_width(3),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("a{i}"),
            (x + 0.04, y + 0.04),
            ("sans-serif", 13).into_font().color(&color),
        )))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn probe(critic: &str, dims: usize, baseline: Option<f64>) -> ProbeRow {
        let grid = 5;
        ProbeRow {
            job_key: "a".into(),
            method: "savo".into(),
            env: "landscape".into(),
            seed: 0,
            config: json!({"list_len": 2}),
            step: 10,
            critic: critic.into(),
            grid,
            dims,
            baseline,
            values: (0..grid.pow(dims as u32)).map(|v| v as f64).collect(),
            proposals: vec![vec![0.5, -0.5], vec![-0.25, 0.75]],
        }
    }

    #[test]
    fn draws_every_critic_and_the_primary_with_every_proposal() {
        let catalog = crate::catalog::Catalog::builtin();
        let dir = tempfile::tempdir().unwrap();
        let mut figures = Figures::default();
        render(
            &catalog,
            &[probe("q0", 2, None), probe("q1", 2, Some(12.0))],
            dir.path(),
            &mut figures,
        )
        .unwrap();
        assert_eq!(figures.names(), ["q_landscape_landscape_savo.svg"]);
        let svg = std::fs::read_to_string(&figures.written[0]).unwrap();
        for text in [
            "Q_0 (primary Q1)",
            "Q_1 with a_0..a_1",
            "Q_0 with every a_i",
            "a1",
            "baseline 12.00",
        ] {
            assert!(svg.contains(text), "missing {text}");
        }
        // A 1-D action task draws lines instead of heatmaps.
        let mut figures = Figures::default();
        render(&catalog, &[probe("q0", 1, None)], dir.path(), &mut figures).unwrap();
        assert_eq!(figures.written.len(), 1);
        let mut none = Figures::default();
        render(&catalog, &[], dir.path(), &mut none).unwrap();
        assert!(none.written.is_empty() && none.skipped.len() == 1);
    }
}
