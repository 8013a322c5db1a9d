//! Learning curves: groups of jobs (one method with one setting in one env), their mean over
//! seeds with a band, and the figures made of them: Fig. 2 (a panel per task), Figs. 7, 8, 9
//! (action-set size, summarizers, conditioning), Figs. 4a, 4b (SAVO's diagnostics) and one
//! figure per env with every group.

use super::stats::mean_ci;
use super::style::LineStyle;
use super::title::Title;
use super::{Figures, band_label};
use crate::catalog::Catalog;
use crate::config::same_value;
use crate::store::CurvePoint;
use anyhow::Result;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What the shaded band around a mean curve shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Band {
    /// 95% percentile-bootstrap interval of the mean over seeds.
    #[default]
    Ci,
    /// Standard error of the mean (n-1 standard deviation over sqrt n).
    Se,
    /// The n-1 standard deviation over seeds.
    Std,
}

/// One point of a curve: the mean over seeds at `step` and its band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandPoint {
    pub step: u64,
    pub mean: f64,
    pub low: f64,
    pub high: f64,
    pub seeds: usize,
}

/// One line of a figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub label: String,
    pub style: LineStyle,
    pub points: Vec<BandPoint>,
}

/// A job within a group, ordered by seed first: a group's values come in seed order, so that
/// a bootstrap over them draws the same resamples whatever the job keys are (keys change
/// with the key scheme; seeds do not), as rliable's score matrices do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct JobId<'a> {
    pub seed: u64,
    pub key: &'a str,
}

impl<'a> JobId<'a> {
    pub fn new(seed: u64, key: &'a str) -> Self {
        Self { seed, key }
    }
}

/// One method with one setting in one env: its jobs' curves (job -> step -> value).
#[derive(Debug, Clone)]
pub struct Group<'a> {
    pub label: String,
    pub method: String,
    pub env: String,
    pub config: Value,
    pub jobs: BTreeMap<JobId<'a>, BTreeMap<u64, f64>>,
    /// How this group is drawn in every figure: its method's look for the method's main
    /// setting in the task, a shade of it for each other setting.
    pub look: LineStyle,
    /// The catalog its jobs are read against: the keys its method and task read, their
    /// defaults.
    pub catalog: &'a Catalog,
}

/// Groups are alike when they hold the same jobs in the same look.
impl PartialEq for Group<'_> {
    fn eq(&self, other: &Self) -> bool {
        (
            &self.label,
            &self.method,
            &self.env,
            &self.config,
            &self.jobs,
            self.look,
        ) == (
            &other.label,
            &other.method,
            &other.env,
            &other.config,
            &other.jobs,
            other.look,
        )
    }
}

impl Group<'_> {
    /// The value of `key` this group ran with.
    pub fn setting(&self, key: &str) -> Value {
        setting(&self.config, key, self.catalog.defaults())
    }

    /// The last value of each job.
    pub fn finals(&self) -> Vec<f64> {
        self.jobs
            .values()
            .filter_map(|curve| curve.values().next_back().copied())
            .collect()
    }

    /// The mean of each job's values over its run.
    pub fn run_means(&self) -> Vec<f64> {
        self.jobs
            .values()
            .filter(|curve| !curve.is_empty())
            .map(|curve| super::stats::mean(&curve.values().copied().collect::<Vec<_>>()))
            .collect()
    }

    /// The last value of each of this group's jobs that `other` holds too.
    pub fn finals_shared_with(&self, other: &Group) -> Vec<f64> {
        self.jobs
            .iter()
            .filter(|(key, _)| other.jobs.contains_key(*key))
            .filter_map(|(_, curve)| curve.values().next_back().copied())
            .collect()
    }

    /// Mean over seeds at every step, with `band`, in the group's look.
    pub fn curve(&self, band: Band) -> Curve {
        let mut by_step: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
        for curve in self.jobs.values() {
            for (step, r) in curve {
                by_step.entry(*step).or_default().push(*r);
            }
        }
        let points = by_step
            .into_iter()
            .map(|(step, values)| band_point(step, &values, band))
            .collect();
        Curve {
            label: self.label.clone(),
            style: self.look,
            points,
        }
    }
}

fn band_point(step: u64, values: &[f64], band: Band) -> BandPoint {
    let n = values.len();
    let mean = values.iter().sum::<f64>() / n as f64;
    let sd = if n > 1 {
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    let (low, high) = match band {
        Band::Ci => {
            let e = mean_ci(values, step);
            (e.low, e.high)
        }
        Band::Se => (mean - sd / (n as f64).sqrt(), mean + sd / (n as f64).sqrt()),
        Band::Std => (mean - sd, mean + sd),
    };
    BandPoint {
        step,
        mean,
        low,
        high,
        seeds: n,
    }
}

/// Groups one env's points by method and configuration (the keys the job reads whose values
/// differ from the defaults: a job stored by a build that knew fewer keys is in the group of
/// the same configuration stored by a later one, and jobs stored by sweeps that set keys they
/// do not read in one group, as they share a job key). A label names the method and the keys that differ
/// between that method's groups, among those the method and task read. Each method's
/// [`primary`] group gets the method's look, its other groups shades of it in order.
pub fn groups_of<'a>(catalog: &'a Catalog, points: &[&'a CurvePoint]) -> Vec<Group<'a>> {
    type Jobs<'a> = BTreeMap<JobId<'a>, BTreeMap<u64, f64>>;
    let defaults = catalog.defaults();
    let mut groups: BTreeMap<(String, String, String), Jobs> = BTreeMap::new();
    for p in points {
        let reads = |key: &str| catalog.reads_key(&p.method, &p.env, key);
        let config =
            serde_json::to_string(&departures(&p.config, defaults, reads)).unwrap_or_default();
        groups
            .entry((p.env.clone(), p.method.clone(), config))
            .or_default()
            .entry(JobId::new(p.seed, &p.job_key))
            .or_default()
            .insert(p.step, p.return_mean);
    }
    let mut groups: Vec<Group> = groups
        .into_iter()
        .map(|((env, method, config), jobs)| Group {
            label: String::new(),
            look: LineStyle::of_method(catalog, &method),
            method,
            env,
            config: serde_json::from_str(&config).unwrap_or(Value::Null),
            jobs,
            catalog,
        })
        .collect();
    let labels: Vec<String> = groups
        .iter()
        .map(|g| {
            let siblings: Vec<&Value> = groups
                .iter()
                .filter(|s| s.method == g.method && s.env == g.env)
                .map(|s| &s.config)
                .collect();
            let setting: Vec<String> = varying_keys(defaults, &siblings)
                .into_iter()
                .filter(|k| catalog.reads_key(&g.method, &g.env, k))
                .map(|k| format!("{k}={}", shown(&setting(&g.config, &k, defaults))))
                .collect();
            if setting.is_empty() {
                g.method.clone()
            } else {
                format!("{} {}", g.method, setting.join(" "))
            }
        })
        .collect();
    for (g, label) in groups.iter_mut().zip(labels) {
        g.label = label;
    }
    let main: Vec<(String, Value)> = primary(&groups)
        .iter()
        .map(|g| (g.method.clone(), g.config.clone()))
        .collect();
    let mut others: BTreeMap<String, usize> = BTreeMap::new();
    for g in &mut groups {
        if !main.iter().any(|(m, c)| *m == g.method && *c == g.config) {
            let n = others.entry(g.method.clone()).or_default();
            *n += 1;
            g.look = LineStyle::of_variant(catalog, &g.method, *n);
        }
    }
    groups
}

/// `groups` (a subset of one task's jobs, as a diagnostic metric holds them) in the looks
/// their settings have among all of the task's groups, `all`, so that a setting looks the
/// same in every figure.
fn looks_from<'a>(mut groups: Vec<Group<'a>>, all: &[Group]) -> Vec<Group<'a>> {
    for g in &mut groups {
        if let Some(same) = all
            .iter()
            .find(|a| a.method == g.method && a.config == g.config)
        {
            g.look = same.look;
        }
    }
    groups
}

/// Fig. 2's group of each method in one env: the one that differs from the other groups'
/// most common values in the fewest keys the method reads (a sweep's [[include]] variants
/// such as other K lose to the grid's own job), then the one with most seeds, then the one
/// nearest the defaults (of two settings run alike, the default's), so that the choice never
/// rests on the order groups are stored in. Methods in the catalog's order.
pub fn primary<'g, 'a>(groups: &'g [Group<'a>]) -> Vec<&'g Group<'a>> {
    let Some(catalog) = groups.first().map(|g| g.catalog) else {
        return Vec::new();
    };
    let defaults = catalog.defaults();
    let reads_key = |method: &str, env: &str, key: &str| catalog.reads_key(method, env, key);
    let keys = varying_keys(
        defaults,
        &groups.iter().map(|g| &g.config).collect::<Vec<_>>(),
    );
    let mode = |key: &str| {
        let mut counts: Vec<(Value, usize)> = Vec::new();
        for g in groups {
            let v = setting(&g.config, key, defaults);
            match counts.iter_mut().find(|(c, _)| *c == v) {
                Some((_, n)) => *n += 1,
                None => counts.push((v, 1)),
            }
        }
        counts.into_iter().max_by_key(|(_, n)| *n).map(|(v, _)| v)
    };
    let modes: Vec<(String, Option<Value>)> = keys.iter().map(|k| (k.clone(), mode(k))).collect();
    let distance = |g: &Group| {
        modes
            .iter()
            .filter(|(k, m)| {
                reads_key(&g.method, &g.env, k)
                    && m.as_ref() != Some(&setting(&g.config, k, defaults))
            })
            .count()
    };
    let from_defaults = |g: &Group| {
        keys.iter()
            .filter(|k| reads_key(&g.method, &g.env, k))
            .filter(|k| {
                !defaults
                    .get(*k)
                    .is_some_and(|d| same_value(d, &setting(&g.config, k, defaults)))
            })
            .count()
    };
    let rank = |g: &Group| {
        (
            distance(g),
            std::cmp::Reverse(g.jobs.len()),
            from_defaults(g),
        )
    };
    let mut chosen: Vec<&Group> = Vec::new();
    for g in groups {
        match chosen.iter_mut().find(|c| c.method == g.method) {
            Some(c) => {
                if rank(g) < rank(c) {
                    *c = g;
                }
            }
            None => chosen.push(g),
        }
    }
    chosen.sort_by_key(|g| catalog.method_rank(&g.method));
    chosen
}

/// For each method's primary group, the groups of the same method that differ from it in
/// `key` alone, the primary included, ordered by the key's value. Only where there are two
/// or more.
pub fn variants<'g, 'a>(groups: &'g [Group<'a>], key: &str) -> Vec<Vec<&'g Group<'a>>> {
    let mut out = Vec::new();
    for base in primary(groups) {
        let defaults = base.catalog.defaults();
        let mut same: Vec<&Group> = groups
            .iter()
            .filter(|g| g.method == base.method)
            .filter(|g| {
                let mut configs = [&base.config, &g.config];
                configs.sort_by_key(|c| c.to_string());
                varying_keys(defaults, &configs).iter().all(|k| k == key)
            })
            .collect();
        if same.len() > 1 {
            same.sort_by_key(|g| setting(&g.config, key, defaults).to_string());
            out.push(same);
        }
    }
    out
}

/// A value as a label shows it: strings without their quotes.
pub fn shown(value: &Value) -> String {
    match value {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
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

/// The entries of `config` that the job `reads` and whose values differ from `defaults`
/// (numbers compared as numbers).
fn departures(
    config: &Value,
    defaults: &Map<String, Value>,
    reads: impl Fn(&str) -> bool,
) -> Value {
    match config.as_object() {
        Some(map) => {
            // Sorted, so that builds that stored the keys in other orders agree on the text.
            let mut kept: Vec<(&String, &Value)> = map
                .iter()
                .filter(|(k, v)| !defaults.get(*k).is_some_and(|d| same_value(d, v)))
                .filter(|(k, _)| reads(k))
                .collect();
            kept.sort_by_key(|(k, _)| *k);
            Value::Object(
                kept.into_iter()
                    .map(|(k, v)| (k.clone(), v.clone()))
                    .collect(),
            )
        }
        None => config.clone(),
    }
}

/// Hyperparameters whose value differs between the given configs (a missing key counting as
/// its default), in the order of `defaults` (every key's, `Catalog::defaults`).
pub fn varying_keys(defaults: &Map<String, Value>, configs: &[&Value]) -> Vec<String> {
    let value = |c: &Value, k: &str| setting(c, k, defaults);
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

/// The group of `among` (one method's groups) that shares `group`'s values of the keys those
/// groups differ in, where exactly one does: what `group` is compared with (a sweep that ran
/// both methods at two end epsilons compares each with the other at the same epsilon).
pub fn counterpart<'g, 'a>(group: &Group, among: &[&'g Group<'a>]) -> Option<&'g Group<'a>> {
    let defaults = group.catalog.defaults();
    let axes = varying_keys(
        defaults,
        &among.iter().map(|g| &g.config).collect::<Vec<_>>(),
    );
    let value = |g: &Group, k: &str| setting(&g.config, k, defaults);
    let mut matching = among
        .iter()
        .filter(|t| axes.iter().all(|k| value(t, k) == value(group, k)));
    match (matching.next(), matching.next()) {
        (Some(one), None) => Some(*one),
        _ => None,
    }
}

/// Whether `a` and `b` ran at one value of every key both of their methods read on their
/// task: what makes a comparison of two methods a comparison of methods alone.
pub fn read_alike(a: &Group, b: &Group) -> bool {
    let reads = |g: &Group, k: &str| g.catalog.reads_key(&g.method, &g.env, k);
    !varying_keys(a.catalog.defaults(), &[&a.config, &b.config])
        .iter()
        .any(|k| reads(a, k) && reads(b, k))
}

/// `points` by env.
pub fn by_env(points: &[CurvePoint]) -> BTreeMap<&str, Vec<&CurvePoint>> {
    let mut by_env: BTreeMap<&str, Vec<&CurvePoint>> = BTreeMap::new();
    for p in points {
        by_env.entry(p.env.as_str()).or_default().push(p);
    }
    by_env
}

/// The minor grid lines of every chart: faint, so that curves stand out.
pub const LIGHT_MESH: RGBColor = RGBColor(242, 242, 242);

/// Fig. 2's curves of one env: each method's main group, named by the method alone.
fn main_curves(groups: &[Group], band: Band) -> Vec<Curve> {
    primary(groups)
        .into_iter()
        .map(|g| {
            let mut curve = g.curve(band);
            curve.label = g.method.clone();
            curve
        })
        .collect()
}

/// The curves of `groups`, each in its group's look.
fn curves_of(groups: &[&Group], band: Band) -> Vec<Curve> {
    groups.iter().map(|g| g.curve(band)).collect()
}

/// Writes the learning-curve figures: `fig2_learning_curves.svg`, `fig7_action_set_size.svg`,
/// `fig8_summarizers.svg`, `fig9_conditioning.svg` and `learning_curves_{env}.svg`.
pub fn render(
    catalog: &Catalog,
    points: &[CurvePoint],
    band: Band,
    out: &Path,
    figures: &mut Figures,
) -> Result<()> {
    let envs = by_env(points);
    let groups: BTreeMap<&str, Vec<Group>> = envs
        .iter()
        .map(|(env, points)| (*env, groups_of(catalog, points)))
        .collect();
    let panels: Vec<Panel> = groups
        .iter()
        .map(|(env, groups)| Panel::new(env, main_curves(groups, band)))
        .collect();
    grid(
        out.join("fig2_learning_curves.svg"),
        "Fig. 2: evaluation return, each method's main setting",
        ("return", band),
        &panels,
        figures,
    )?;

    let recsim: Vec<Panel> = groups
        .iter()
        .filter(|(env, _)| env.starts_with("recsim") && **env != "recsim-data")
        .map(|(env, groups)| Panel::new(env, main_curves(groups, band)))
        .collect();
    if recsim.len() >= 2 {
        grid(
            out.join("fig7_action_set_size.svg"),
            "Fig. 7: RecSim action-set size",
            ("return", band),
            &recsim,
            figures,
        )?;
    } else {
        figures.skipped(
            "fig7_action_set_size.svg",
            "needs jobs on two or more of recsim, recsim-100k, recsim-500k",
        );
    }

    for (file, title, key) in [
        ("fig8_summarizers.svg", "Fig. 8: summarizers", "summarizer"),
        (
            "fig9_conditioning.svg",
            "Fig. 9: conditioning",
            "conditioning",
        ),
    ] {
        let panels: Vec<Panel> = groups
            .iter()
            .flat_map(|(env, groups)| {
                variants(groups, key).into_iter().map(move |set| {
                    Panel::new(&format!("{env}: {}", set[0].method), curves_of(&set, band))
                })
            })
            .collect();
        if panels.is_empty() {
            figures.skipped(
                file,
                &format!("needs groups of a method that differ in `{key}` alone"),
            );
        } else {
            grid(out.join(file), title, ("return", band), &panels, figures)?;
        }
    }

    for (env, groups) in &groups {
        let curves = curves_of(&groups.iter().collect::<Vec<_>>(), band);
        one_panel(
            out,
            format!("learning_curves_{env}.svg"),
            &format!("{env}: evaluation return, every group"),
            "return",
            band,
            (env, curves),
            figures,
        )?;
    }
    Ok(())
}

/// Figs. 4a and 4b, per env where the jobs recorded them: `q_improvement_{env}.svg` (the
/// mean Q1 gain of the executed action over a_0) and `actor0_{env}.svg` (each group's return
/// beside that of its actor 0 alone).
pub fn render_diagnostics(
    catalog: &Catalog,
    returns: &[CurvePoint],
    improvement: &[CurvePoint],
    actor0: &[CurvePoint],
    band: Band,
    out: &Path,
    figures: &mut Figures,
) -> Result<()> {
    let returns = by_env(returns);
    let all: BTreeMap<&str, Vec<Group>> = returns
        .iter()
        .map(|(env, points)| (*env, groups_of(catalog, points)))
        .collect();
    let all_of = |env: &str| all.get(env).map_or(&[][..], Vec::as_slice);
    if improvement.is_empty() {
        figures.skipped("q_improvement_{env}.svg", "no job recorded `q_improvement`");
    }
    for (env, points) in by_env(improvement) {
        let groups = looks_from(groups_of(catalog, &points), all_of(env));
        let curves = curves_of(&groups.iter().collect::<Vec<_>>(), band);
        one_panel(
            out,
            format!("q_improvement_{env}.svg"),
            &format!("Fig. 4a, {env}: Q1(executed) - Q1(a_0)"),
            "Q improvement",
            band,
            (env, curves),
            figures,
        )?;
    }
    if actor0.is_empty() {
        figures.skipped("actor0_{env}.svg", "no job recorded `return_actor0`");
    }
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
        let full = looks_from(groups_of(catalog, &full), all_of(env));
        let alone = looks_from(groups_of(catalog, &alone), all_of(env));
        // The group's colour; solid for the whole list, dashed for actor 0 alone.
        let mut curves = Vec::new();
        for (list, one) in full.iter().zip(&alone) {
            let mut c = list.curve(band);
            c.style.dash = None;
            c.label = format!("{} (whole list)", list.label);
            curves.push(c);
            let mut c = one.curve(band);
            c.style.dash = Some(ACTOR0_DASH);
            c.label = format!("{} (actor 0 alone)", one.label);
            curves.push(c);
        }
        one_panel(
            out,
            format!("actor0_{env}.svg"),
            &format!("Fig. 4b, {env}: the list against actor 0 alone"),
            "return",
            band,
            (env, curves),
            figures,
        )?;
    }
    Ok(())
}

/// How Fig. 4b draws actor 0 alone beside its whole list.
const ACTOR0_DASH: (u32, u32) = (4, 4);

/// Writes `file` in `out`: one panel of `curves` for `env`.
fn one_panel(
    out: &Path,
    file: String,
    title: &str,
    quantity: &str,
    band: Band,
    (env, curves): (&str, Vec<Curve>),
    figures: &mut Figures,
) -> Result<()> {
    grid(
        out.join(file),
        title,
        (quantity, band),
        &[Panel::new(env, curves)],
        figures,
    )
}

/// One panel of a grid: a title and its curves.
pub struct Panel {
    pub title: String,
    pub curves: Vec<Curve>,
}

impl Panel {
    pub fn new(title: &str, curves: Vec<Curve>) -> Self {
        Self {
            title: title.to_string(),
            curves,
        }
    }
}

/// Columns and rows for `n` panels: at most four columns.
pub fn layout(n: usize) -> (usize, usize) {
    let cols = (n as f64).sqrt().ceil().clamp(1.0, 4.0) as usize;
    (cols, n.div_ceil(cols).max(1))
}

/// A grid of learning-curve panels of `quantity` with one legend under them naming every
/// curve once, written to `path` and recorded in `figures` with what it shows.
pub fn grid(
    path: PathBuf,
    title: &str,
    (quantity, band): (&str, Band),
    panels: &[Panel],
    figures: &mut Figures,
) -> Result<()> {
    let (cols, rows) = layout(panels.len());
    let mut legend: Vec<(String, LineStyle)> = Vec::new();
    for c in panels.iter().flat_map(|p| &p.curves) {
        if !legend.iter().any(|(l, _)| *l == c.label) {
            legend.push((c.label.clone(), c.style));
        }
    }
    let w = 460 * cols as u32;
    let key_layout = Legend::new(&legend, w);
    let heading = Title::fit(title, 22.0, w);
    let h = heading.height() + 340 * rows as u32 + key_layout.height();
    {
        let root = SVGBackend::new(&path, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = heading.draw(&root)?;
        let (body, key) = root.split_vertically(340 * rows as u32);
        for (area, panel) in body.split_evenly((rows, cols)).iter().zip(panels) {
            draw_panel(area, &panel.title, quantity, band, &panel.curves)?;
        }
        key_layout.draw(&key)?;
        root.present()?;
    }
    let tasks: Vec<&str> = panels.iter().map(|p| p.title.as_str()).collect();
    let lines: Vec<&str> = legend.iter().map(|(l, _)| l.as_str()).collect();
    figures.drawn(
        path,
        panels.len(),
        format!(
            "{} on {}: {} ({}).",
            if panels.len() == 1 {
                "One panel"
            } else {
                "Panels"
            },
            tasks.join(", "),
            lines.join(", "),
            band_label(band)
        ),
    );
    Ok(())
}

fn draw_panel(
    area: &DrawingArea<SVGBackend, Shift>,
    title: &str,
    quantity: &str,
    band: Band,
    curves: &[Curve],
) -> Result<()> {
    let all = curves.iter().flat_map(|c| c.points.iter());
    let (mut x_max, mut y_min, mut y_max) = (1u64, f64::INFINITY, f64::NEG_INFINITY);
    for p in all {
        x_max = x_max.max(p.step);
        y_min = y_min.min(p.low);
        y_max = y_max.max(p.high);
    }
    if !y_min.is_finite() {
        (y_min, y_max) = (0.0, 1.0);
    }
    let pad = ((y_max - y_min) * 0.05).max(1e-6);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        // Room for the last step's label, centred on the plot's right edge.
        .margin_right(24)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0u64..x_max, (y_min - pad)..(y_max + pad))?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc(format!("{quantity} ({})", band_label(band)))
        .x_labels(5)
        .x_label_formatter(&super::ticks::count)
        .y_label_formatter(&super::ticks::number)
        .light_line_style(LIGHT_MESH)
        .draw()?;
    for curve in curves {
        let upper = curve.points.iter().map(|p| (p.step, p.high));
        let lower = curve.points.iter().rev().map(|p| (p.step, p.low));
        chart.draw_series(std::iter::once(Polygon::new(
            upper.chain(lower).collect::<Vec<_>>(),
            curve.style.color.mix(0.15).filled(),
        )))?;
        curve.style.path(
            &mut chart,
            curve.points.iter().map(|p| (p.step, p.mean)).collect(),
        )?;
    }
    Ok(())
}

/// Pixels per character of a 14 px sans-serif label, a little over DejaVu Sans's average, so
/// that a laid-out label never runs into the next column.
const LEGEND_CHAR_PX: f64 = 8.0;
/// The line sample and the gap before a label.
const LEGEND_SAMPLE_PX: i32 = 38;
const LEGEND_LINE_PX: i32 = 18;

/// A legend's layout for a strip `width` pixels wide: up to three entries per row, fewer when
/// the longest label would not fit, and a label longer than its column wrapped at spaces.
pub struct Legend<'a> {
    entries: &'a [(String, LineStyle)],
    cols: usize,
    col_px: i32,
    lines: Vec<Vec<String>>,
}

impl<'a> Legend<'a> {
    pub fn new(entries: &'a [(String, LineStyle)], width: u32) -> Self {
        let usable = width as i32 - 20;
        let longest = entries
            .iter()
            .map(|(l, _)| l.chars().count())
            .max()
            .unwrap_or(0);
        let entry_px = LEGEND_SAMPLE_PX + (longest as f64 * LEGEND_CHAR_PX) as i32 + 16;
        let cols = ((usable / entry_px.max(1)) as usize).clamp(1, 3);
        let col_px = usable / cols as i32;
        let chars = (((col_px - LEGEND_SAMPLE_PX - 8) as f64 / LEGEND_CHAR_PX) as usize).max(8);
        let lines = entries.iter().map(|(l, _)| wrap(l, chars)).collect();
        Self {
            entries,
            cols,
            col_px,
            lines,
        }
    }

    /// Each row's height: its tallest entry's lines.
    fn row_heights(&self) -> Vec<i32> {
        self.lines
            .chunks(self.cols)
            .map(|row| {
                let lines = row.iter().map(Vec::len).max().unwrap_or(1) as i32;
                LEGEND_LINE_PX * lines + 6
            })
            .collect()
    }

    /// The strip's height in pixels.
    pub fn height(&self) -> u32 {
        (self.row_heights().iter().sum::<i32>() + 8) as u32
    }

    pub fn draw(&self, area: &DrawingArea<SVGBackend, Shift>) -> Result<()> {
        let mut top = 4;
        for (row, height) in self.row_heights().into_iter().enumerate() {
            for col in 0..self.cols {
                let i = row * self.cols + col;
                let Some((_, style)) = self.entries.get(i) else {
                    break;
                };
                let (x, y) = (10 + self.col_px * col as i32, top + 9);
                let sample = vec![(x, y), (x + 30, y)];
                let stroke = style.color.stroke_width(3);
                match style.dash {
                    Some((d, g)) => area.draw(&DashedPathElement::new(sample, d, g, stroke))?,
                    None => area.draw(&PathElement::new(sample, stroke))?,
                }
                for (n, line) in self.lines[i].iter().enumerate() {
                    area.draw(&Text::new(
                        line.clone(),
                        (x + LEGEND_SAMPLE_PX, y - 7 + LEGEND_LINE_PX * n as i32),
                        ("sans-serif", 14).into_font(),
                    ))?;
                }
            }
            top += height;
        }
        Ok(())
    }
}

/// `text` in lines of at most `chars` characters, broken at spaces (a word longer than a
/// line stays whole).
fn wrap(text: &str, chars: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split(' ') {
        match lines.last_mut() {
            Some(line) if line.chars().count() + 1 + word.chars().count() <= chars => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn point(key: &str, method: &str, config: Value, step: u64, r: f64) -> CurvePoint {
        CurvePoint {
            job_key: key.into(),
            method: method.into(),
            env: "landscape".into(),
            seed: 0,
            config,
            step,
            return_mean: r,
        }
    }

    #[test]
    fn legends_fit_their_labels_in_the_strip() {
        let catalog = crate::catalog::Catalog::builtin();
        let style = LineStyle::of_method(&catalog, "td3");
        let short: Vec<(String, LineStyle)> = ["td3", "savo", "cem", "ensemble"]
            .map(|m| (m.to_string(), style))
            .into();
        let legend = Legend::new(&short, 920);
        assert_eq!(legend.cols, 3);
        assert_eq!(legend.row_heights().len(), 2);

        let long =
            "td3 total_steps=250000 eval_every=25000 update_every=1250 eps_decay_steps=12000";
        let entries = vec![(long.to_string(), style), ("savo".to_string(), style)];
        let legend = Legend::new(&entries, 460);
        assert_eq!(
            legend.cols, 1,
            "a label wider than a third of the strip gets a row"
        );
        let width =
            |line: &String| LEGEND_SAMPLE_PX as f64 + line.chars().count() as f64 * LEGEND_CHAR_PX;
        assert!(legend.lines[0].len() > 1);
        assert!(
            legend.lines[0]
                .iter()
                .all(|l| width(l) <= legend.col_px as f64),
            "{:?}",
            legend.lines[0]
        );
        assert_eq!(legend.lines[0].join(" "), long, "wrapping keeps every word");
        assert!(legend.height() > Legend::new(&short, 920).height());
    }

    #[test]
    fn groups_seeds_and_labels_only_what_a_method_reads() {
        let catalog = crate::catalog::Catalog::builtin();
        let k = |k: u64| json!({"list_len": k, "gamma": 0.99});
        let points = [
            point("a", "savo", k(3), 0, 1.0),
            point("b", "savo", k(3), 0, 3.0),
            point("a", "savo", k(3), 10, 5.0),
            point("c", "savo", k(5), 0, 0.0),
            point("d", "cem", k(3), 0, 0.0),
            point("e", "td3", k(1), 0, 0.0),
        ];
        let refs: Vec<&CurvePoint> = points.iter().collect();
        let groups = groups_of(&catalog, &refs);
        let labels: Vec<&str> = groups.iter().map(|g| g.label.as_str()).collect();
        assert_eq!(labels, ["cem", "savo list_len=3", "savo list_len=5", "td3"]);
        let curve = groups[1].curve(Band::Std);
        let first = curve.points[0];
        assert_eq!((first.step, first.mean, first.seeds), (0, 2.0, 2));
        // n-1 standard deviation of [1, 3].
        assert!((first.high - first.mean - 2f64.sqrt()).abs() < 1e-12);
        let se = groups[1].curve(Band::Se).points[0];
        assert!((se.high - se.mean - 1.0).abs() < 1e-12);
        let ci = groups[1].curve(Band::Ci).points[0];
        assert!(ci.low >= 1.0 && ci.high <= 3.0 && ci.low < ci.high);
        // Fig. 2 takes K = 3 (the common value) for savo; list_len varies for savo alone.
        let main: Vec<&str> = primary(&groups).iter().map(|g| g.label.as_str()).collect();
        assert_eq!(main, ["td3", "savo list_len=3", "cem"]);
        let ks = variants(&groups, "list_len");
        assert_eq!(ks.len(), 1);
        assert_eq!(ks[0].len(), 2);
        assert!(variants(&groups, "summarizer").is_empty());
    }

    /// A job stored before a key existed (its config lacks it) and one stored after, with the
    /// key at its default, are one group; a value away from the default is another.
    #[test]
    fn a_key_added_at_its_default_does_not_split_a_group() {
        let catalog = crate::catalog::Catalog::builtin();
        let before = json!({"list_len": 3});
        let after = json!({"list_len": 3, "selection_critic": "q1"});
        let changed = json!({"list_len": 3, "selection_critic": "min_twin"});
        let points = [
            point("a", "savo", before, 0, 1.0),
            point("b", "savo", after, 0, 3.0),
            point("c", "savo", changed, 0, 5.0),
        ];
        let refs: Vec<&CurvePoint> = points.iter().collect();
        let groups = groups_of(&catalog, &refs);
        let seeds: Vec<(&str, usize)> = groups
            .iter()
            .map(|g| (g.label.as_str(), g.jobs.len()))
            .collect();
        assert_eq!(
            seeds,
            [
                ("savo selection_critic=min_twin", 1),
                ("savo selection_critic=q1", 2)
            ]
        );
    }

    /// Of two settings run alike (as many seeds, neither the sweep's grid value), Fig. 2 takes
    /// the default's, whichever is stored first.
    #[test]
    fn of_two_settings_run_alike_the_main_one_is_the_defaults() {
        let catalog = crate::catalog::Catalog::builtin();
        let default = catalog.defaults()["selection_critic"].clone();
        assert_eq!(default, json!("q1"));
        for order in [["q1", "min_twin"], ["min_twin", "q1"]] {
            let points: Vec<CurvePoint> = order
                .iter()
                .map(|c| point(c, "savo", json!({ "selection_critic": c }), 0, 1.0))
                .collect();
            let refs: Vec<&CurvePoint> = points.iter().collect();
            let groups = groups_of(&catalog, &refs);
            let main = primary(&groups);
            assert_eq!(main.len(), 1);
            assert_eq!(main[0].setting("selection_critic"), default, "{order:?}");
            assert_eq!(main[0].look, LineStyle::of_method(&catalog, "savo"));
        }
    }

    /// A build that stored the same keys in another order puts its jobs in the same group.
    #[test]
    fn keys_stored_in_another_order_do_not_split_a_group() {
        let catalog = crate::catalog::Catalog::builtin();
        let one: Value = serde_json::from_str(r#"{"tau": 0.5, "gamma": 0.5}"#).unwrap();
        let other: Value = serde_json::from_str(r#"{"gamma": 0.5, "tau": 0.5}"#).unwrap();
        let points = [
            point("a", "savo", one, 0, 1.0),
            point("b", "savo", other, 0, 3.0),
        ];
        let refs: Vec<&CurvePoint> = points.iter().collect();
        let groups = groups_of(&catalog, &refs);
        assert_eq!(groups.len(), 1, "{groups:?}");
        assert_eq!(groups[0].jobs.len(), 2);
    }

    #[test]
    fn renders_the_figures_and_names_what_it_skips() {
        let catalog = crate::catalog::Catalog::builtin();
        let dir = tempfile::tempdir().unwrap();
        let points = [
            point("a", "td3", json!({}), 0, 1.0),
            point("a", "td3", json!({}), 10, 2.0),
        ];
        let mut figures = Figures::default();
        render(&catalog, &points, Band::Ci, dir.path(), &mut figures).unwrap();
        let names = figures.names();
        assert_eq!(
            names,
            ["fig2_learning_curves.svg", "learning_curves_landscape.svg"]
        );
        assert!(figures.skipped.iter().any(|s| s.starts_with("fig7")));
        let svg = std::fs::read_to_string(dir.path().join("fig2_learning_curves.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("landscape") && svg.contains("td3"));
    }

    #[test]
    fn diagnostics_are_drawn_only_where_recorded() {
        let catalog = crate::catalog::Catalog::builtin();
        let dir = tempfile::tempdir().unwrap();
        let k = |k: u64| json!({ "list_len": k });
        let returns = [
            point("a", "savo", k(3), 0, 1.0),
            point("b", "td3", k(1), 0, 2.0),
        ];
        let improvement = [
            point("a", "savo", k(3), 0, 0.1),
            point("a", "savo", k(3), 10, 0.2),
        ];
        let alone = [point("a", "savo", k(3), 0, 0.5)];
        let mut figures = Figures::default();
        render_diagnostics(
            &catalog,
            &returns,
            &improvement,
            &alone,
            Band::Ci,
            dir.path(),
            &mut figures,
        )
        .unwrap();
        assert_eq!(
            figures.names(),
            ["q_improvement_landscape.svg", "actor0_landscape.svg"]
        );
        let svg = std::fs::read_to_string(&figures.written[1]).unwrap();
        assert!(
            svg.contains("(whole list)") && svg.contains("(actor 0 alone)"),
            "{svg}"
        );
        assert!(!svg.contains("td3"), "td3 records no actor 0 alone");
        let mut none = Figures::default();
        render_diagnostics(
            &catalog,
            &returns,
            &[],
            &[],
            Band::Ci,
            dir.path(),
            &mut none,
        )
        .unwrap();
        assert!(none.written.is_empty() && none.skipped.len() == 2);
    }
}
