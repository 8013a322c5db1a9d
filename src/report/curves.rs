//! Learning curves: one SVG per env, one line per method (and setting), mean over seeds with a
//! band of one standard deviation (the paper's "seed variance shown with shading").

use crate::config::TrainConfig;
use crate::store::CurvePoint;
use crate::train::mean_std;
use anyhow::Result;
use plotters::prelude::*;
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One line of a figure: a method with one setting, aggregated over seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub label: String,
    /// (step, mean, std, seeds) in step order.
    pub points: Vec<(u64, f64, f64, usize)>,
}

/// One method with one setting in one env: its jobs' curves (job key -> step -> return).
#[derive(Debug, Clone, PartialEq)]
pub struct Group<'a> {
    pub label: String,
    pub method: String,
    pub config: Value,
    pub jobs: BTreeMap<&'a str, BTreeMap<u64, f64>>,
}

/// Groups one env's points by method and configuration; labels name what differs.
pub fn groups_of<'a>(points: &[&'a CurvePoint]) -> Vec<Group<'a>> {
    type Jobs<'a> = BTreeMap<&'a str, BTreeMap<u64, f64>>;
    let mut groups: BTreeMap<(String, String), Jobs> = BTreeMap::new();
    for p in points {
        let config = serde_json::to_string(&p.config).unwrap_or_default();
        groups
            .entry((p.method.clone(), config))
            .or_default()
            .entry(p.job_key.as_str())
            .or_default()
            .insert(p.step, p.return_mean);
    }
    let configs: Vec<&Value> = points.iter().map(|p| &p.config).collect();
    let varying = varying_keys(&configs);
    let defaults = TrainConfig::default_map();
    groups
        .into_iter()
        .map(|((method, config), jobs)| {
            let config: Value = serde_json::from_str(&config).unwrap_or(Value::Null);
            let setting: Vec<String> = varying
                .iter()
                .map(|k| format!("{k}={}", setting(&config, k, &defaults)))
                .collect();
            let label = if setting.is_empty() {
                method.clone()
            } else {
                format!("{method} {}", setting.join(" "))
            };
            Group {
                label,
                method,
                config,
                jobs,
            }
        })
        .collect()
}

/// One env's curves: each group's mean and std over seeds at every step.
pub fn curves_of(points: &[&CurvePoint]) -> Vec<Curve> {
    groups_of(points)
        .into_iter()
        .map(|group| {
            let mut by_step: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for curve in group.jobs.values() {
                for (step, r) in curve {
                    by_step.entry(*step).or_default().push(*r);
                }
            }
            let points = by_step
                .into_iter()
                .map(|(step, rs)| {
                    let (mean, std) = mean_std(&rs);
                    (step, mean, std, rs.len())
                })
                .collect();
            Curve {
                label: group.label,
                points,
            }
        })
        .collect()
}

/// The value of `key` in a stored `config`; a key missing from it was added since, and the
/// job ran at its default.
pub fn setting(config: &Value, key: &str, defaults: &Map<String, Value>) -> Value {
    config
        .get(key)
        .or_else(|| defaults.get(key))
        .cloned()
        .unwrap_or(Value::Null)
}

/// Hyperparameters whose value differs between the given configs (a missing key counting as
/// its default).
pub fn varying_keys(configs: &[&Value]) -> Vec<String> {
    let defaults = TrainConfig::default_map();
    let value = |c: &Value, k: &str| setting(c, k, &defaults);
    let Some(first) = configs.first() else {
        return Vec::new();
    };
    let mut keys: Vec<&String> = configs
        .iter()
        .filter_map(|c| c.as_object())
        .flat_map(|c| c.keys())
        .collect();
    keys.sort_by_key(|k| defaults.keys().position(|d| d == *k).unwrap_or(usize::MAX));
    keys.dedup();
    keys.into_iter()
        .filter(|k| configs.iter().any(|c| value(c, k) != value(first, k)))
        .cloned()
        .collect()
}

/// `points` by env.
pub fn by_env(points: &[CurvePoint]) -> BTreeMap<&str, Vec<&CurvePoint>> {
    let mut by_env: BTreeMap<&str, Vec<&CurvePoint>> = BTreeMap::new();
    for p in points {
        by_env.entry(p.env.as_str()).or_default().push(p);
    }
    by_env
}

/// Writes `learning_curves_{env}.svg` into `out` for every env among `points`.
pub fn render(points: &[CurvePoint], out: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for (env, points) in by_env(points) {
        let path = out.join(format!("learning_curves_{env}.svg"));
        plot(
            &format!("{env}: evaluation return"),
            "return",
            &curves_of(&points),
            &path,
        )?;
        written.push(path);
    }
    Ok(written)
}

/// The paper's Fig. 4a and 4b, per env where the jobs recorded them: `q_improvement_{env}.svg`
/// (the mean Q1 gain of the executed action over a_0, from `q_improvement` points) and
/// `actor0_{env}.svg` (each group's evaluation return beside that of its actor 0 alone, from
/// `returns` and `actor0` points).
pub fn render_diagnostics(
    returns: &[CurvePoint],
    improvement: &[CurvePoint],
    actor0: &[CurvePoint],
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for (env, points) in by_env(improvement) {
        let path = out.join(format!("q_improvement_{env}.svg"));
        let title = format!("{env}: Q1(chosen) - Q1(a_0)");
        plot(&title, "Q improvement", &curves_of(&points), &path)?;
        written.push(path);
    }
    let returns = by_env(returns);
    for (env, alone) in by_env(actor0) {
        let keys: std::collections::HashSet<&str> =
            alone.iter().map(|p| p.job_key.as_str()).collect();
        let full: Vec<&CurvePoint> = returns
            .get(env)
            .into_iter()
            .flatten()
            .copied()
            .filter(|p| keys.contains(p.job_key.as_str()))
            .collect();
        let mut curves = Vec::new();
        for (suffix, points) in [("all K", &full), ("actor 0 alone", &alone)] {
            curves.extend(curves_of(points).into_iter().map(|mut c| {
                c.label = format!("{} ({suffix})", c.label);
                c
            }));
        }
        let path = out.join(format!("actor0_{env}.svg"));
        plot(
            &format!("{env}: the list against actor 0 alone"),
            "return",
            &curves,
            &path,
        )?;
        written.push(path);
    }
    Ok(written)
}

fn plot(title: &str, quantity: &str, curves: &[Curve], path: &Path) -> Result<()> {
    let all = curves.iter().flat_map(|c| c.points.iter());
    let (mut x_max, mut y_min, mut y_max) = (1u64, f64::INFINITY, f64::NEG_INFINITY);
    for (step, mean, std, _) in all {
        x_max = x_max.max(*step);
        y_min = y_min.min(mean - std);
        y_max = y_max.max(mean + std);
    }
    if !y_min.is_finite() {
        (y_min, y_max) = (0.0, 1.0);
    }
    let pad = ((y_max - y_min) * 0.05).max(1e-6);
    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(0u64..x_max, (y_min - pad)..(y_max + pad))?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc(format!("{quantity} (mean ± std over seeds)"))
        .draw()?;
    for (i, curve) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let upper = curve.points.iter().map(|(s, m, sd, _)| (*s, m + sd));
        let lower = curve.points.iter().rev().map(|(s, m, sd, _)| (*s, m - sd));
        chart.draw_series(std::iter::once(Polygon::new(
            upper.chain(lower).collect::<Vec<_>>(),
            color.mix(0.2).filled(),
        )))?;
        let seeds = curve.points.iter().map(|p| p.3).max().unwrap_or(0);
        chart
            .draw_series(LineSeries::new(
                curve.points.iter().map(|(s, m, _, _)| (*s, *m)),
                color.stroke_width(2),
            ))?
            .label(format!("{} (n={seeds})", curve.label))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn point(key: &str, method: &str, k: u64, step: u64, r: f64) -> CurvePoint {
        CurvePoint {
            job_key: key.into(),
            method: method.into(),
            env: "landscape".into(),
            seed: 0,
            config: json!({"list_len": k, "gamma": 0.99}),
            step,
            return_mean: r,
        }
    }

    #[test]
    fn groups_seeds_and_labels_what_differs() {
        let points = [
            point("a", "td3", 1, 0, 1.0),
            point("b", "td3", 1, 0, 3.0),
            point("a", "td3", 1, 10, 5.0),
            point("c", "td3", 3, 0, 0.0),
        ];
        let refs: Vec<&CurvePoint> = points.iter().collect();
        let curves = curves_of(&refs);
        assert_eq!(curves.len(), 2);
        assert_eq!(curves[0].label, "td3 list_len=1");
        assert_eq!(curves[0].points, vec![(0, 2.0, 1.0, 2), (10, 5.0, 0.0, 1)]);
        assert_eq!(curves[1].label, "td3 list_len=3");
    }

    #[test]
    fn diagnostics_are_drawn_only_where_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let returns = [point("a", "savo", 3, 0, 1.0), point("b", "td3", 1, 0, 2.0)];
        let improvement = [
            point("a", "savo", 3, 0, 0.1),
            point("a", "savo", 3, 10, 0.2),
        ];
        let alone = [point("a", "savo", 3, 0, 0.5)];
        let written = render_diagnostics(&returns, &improvement, &alone, dir.path()).unwrap();
        let names: Vec<String> = written
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            ["q_improvement_landscape.svg", "actor0_landscape.svg"]
        );
        let svg = std::fs::read_to_string(&written[1]).unwrap();
        assert!(
            svg.contains("(all K)") && svg.contains("(actor 0 alone)"),
            "{svg}"
        );
        assert!(!svg.contains("td3"), "td3 records no actor 0 alone");
        assert!(
            render_diagnostics(&returns, &[], &[], dir.path())
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn renders_an_svg_per_env() {
        let dir = tempfile::tempdir().unwrap();
        let points = [point("a", "td3", 1, 0, 1.0), point("a", "td3", 1, 10, 2.0)];
        let written = render(&points, dir.path()).unwrap();
        assert_eq!(written.len(), 1);
        let svg = std::fs::read_to_string(&written[0]).unwrap();
        assert!(svg.contains("<svg") && svg.contains("landscape") && svg.contains("td3"));
    }
}
