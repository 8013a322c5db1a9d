//! rliable's statistics (Agarwal et al. 2021; SPEC section 5) over runs x tasks score
//! matrices: IQM, median, mean and optimality gap with stratified-bootstrap intervals,
//! probability of improvement, performance profiles, and min-max normalization per task.
//!
//! Point estimates follow rliable 1.2.0's float order (NumPy's pairwise summation), so they
//! agree with it to the last bit or two (tests/fixtures/rliable.json). Intervals draw their
//! bootstrap indices from the crate's own ChaCha generator by default; [`Indices::Numpy`]
//! draws exactly the indices rliable draws after `np.random.seed(seed)` (legacy MT19937 with
//! masked rejection), which reproduces its intervals. tests/fixtures/RLIABLE-RECIPE.md says
//! how rliable draws them.

use super::Figures;
use super::curves::{by_env, groups_of, primary};
use super::stats::percentile;
use super::style::LineStyle;
use super::title::Title;
use crate::catalog::Catalog;
use crate::store::CurvePoint;
use anyhow::{Context, Result};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_mt::Mt;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// rliable's default resamples for aggregates and for performance profiles.
pub const AGGREGATE_REPS: usize = 50_000;
pub const PROFILE_REPS: usize = 2_000;
/// Seed of every bootstrap the report draws.
pub const SEED: u32 = 42;

/// A runs x tasks score matrix, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Scores {
    pub runs: usize,
    pub tasks: usize,
    pub values: Vec<f64>,
}

impl Scores {
    /// From rows of equal length (one row per run).
    pub fn from_rows(rows: &[Vec<f64>]) -> Self {
        let tasks = rows.first().map_or(0, Vec::len);
        assert!(rows.iter().all(|r| r.len() == tasks), "ragged score matrix");
        Self {
            runs: rows.len(),
            tasks,
            values: rows.concat(),
        }
    }

    fn at(&self, run: usize, task: usize) -> f64 {
        self.values[run * self.tasks + task]
    }

    fn column(&self, task: usize) -> impl Iterator<Item = f64> + '_ {
        (0..self.runs).map(move |r| self.at(r, task))
    }

    /// NumPy's `mean(axis=0)`: rows added in order, or a pairwise sum for one task.
    fn task_means(&self) -> Vec<f64> {
        if self.tasks == 1 {
            return vec![pairwise_sum(&self.values) / self.runs as f64];
        }
        let mut acc = self.values[..self.tasks].to_vec();
        for r in 1..self.runs {
            for (a, v) in acc.iter_mut().zip(&self.values[r * self.tasks..]) {
                *a += v;
            }
        }
        acc.iter().map(|a| a / self.runs as f64).collect()
    }
}

/// NumPy's pairwise summation (`pairwise_sum` in its loops): exact float order.
fn pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        a.iter().fold(0.0, |s, v| s + v)
    } else if n <= 128 {
        let mut r = [0.0; 8];
        r.copy_from_slice(&a[..8]);
        let body = n - n % 8;
        for chunk in a[8..body].chunks_exact(8) {
            for (acc, v) in r.iter_mut().zip(chunk) {
                *acc += v;
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for v in &a[body..] {
            res += v;
        }
        res
    } else {
        let half = n / 2;
        let half = half - half % 8;
        pairwise_sum(&a[..half]) + pairwise_sum(&a[half..])
    }
}

fn mean(a: &[f64]) -> f64 {
    pairwise_sum(a) / a.len() as f64
}

/// Interquartile mean of every run x task entry (`scipy.stats.trim_mean(x, 0.25, None)`).
pub fn iqm(x: &Scores) -> f64 {
    let mut sorted = x.values.clone();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    mean(&sorted[cut..sorted.len() - cut])
}

/// Median of the per-task means.
pub fn median(x: &Scores) -> f64 {
    let mut means = x.task_means();
    means.sort_by(f64::total_cmp);
    let h = means.len() / 2;
    if means.len() % 2 == 1 {
        means[h]
    } else {
        mean(&means[h - 1..=h])
    }
}

/// Mean of the per-task means.
pub fn task_mean(x: &Scores) -> f64 {
    mean(&x.task_means())
}

/// gamma - mean(min(x, gamma)) over every entry, with gamma = 1.
pub fn optimality_gap(x: &Scores) -> f64 {
    let clipped: Vec<f64> = x.values.iter().map(|v| v.min(1.0)).collect();
    1.0 - mean(&clipped)
}

/// IQM, median, mean and optimality gap, in that order.
pub fn aggregates(x: &Scores) -> Vec<f64> {
    vec![iqm(x), median(x), task_mean(x), optimality_gap(x)]
}

/// Names of [`aggregates`]' entries.
pub const AGGREGATES: [&str; 4] = ["IQM", "median", "mean", "optimality gap"];

/// P(X > Y): the mean over tasks of the Mann-Whitney U / (n_x n_y), ties counting half.
pub fn probability_of_improvement(x: &Scores, y: &Scores) -> f64 {
    assert_eq!(
        x.tasks, y.tasks,
        "the two score matrices need the same tasks"
    );
    let per_task: Vec<f64> = (0..x.tasks)
        .map(|t| {
            let mut u = 0.0;
            for a in x.column(t) {
                for b in y.column(t) {
                    u += if a > b {
                        1.0
                    } else if a == b {
                        0.5
                    } else {
                        0.0
                    };
                }
            }
            u / (x.runs * y.runs) as f64
        })
        .collect();
    mean(&per_task)
}

/// The performance profile: the fraction of entries above each tau (strictly).
pub fn profile(x: &Scores, taus: &[f64]) -> Vec<f64> {
    taus.iter()
        .map(|tau| {
            let above: Vec<f64> = x
                .values
                .iter()
                .map(|v| f64::from(u8::from(*v > *tau)))
                .collect();
            mean(&above)
        })
        .collect()
}

/// Where bootstrap indices come from.
pub enum Indices {
    /// The crate's ChaCha8 generator (the default).
    Own(Box<ChaCha8Rng>),
    /// NumPy's legacy `RandomState` (MT19937), drawn as `randint(0, n)` draws: rliable's.
    Numpy(Box<Mt>),
}

impl Indices {
    pub fn new(exact: bool, seed: u32) -> Self {
        if exact {
            Self::Numpy(Box::new(Mt::new(seed)))
        } else {
            Self::Own(Box::new(ChaCha8Rng::seed_from_u64(u64::from(seed))))
        }
    }

    /// A uniform index in [0, n).
    pub fn below(&mut self, n: usize) -> usize {
        match self {
            Self::Own(rng) => rng.random_range(0..n),
            Self::Numpy(mt) => {
                // Legacy randint: the smallest all-ones mask covering n - 1, reject above it;
                // n = 1 takes no draw.
                let range = (n - 1) as u32;
                if range == 0 {
                    return 0;
                }
                let mask = u32::MAX >> range.leading_zeros();
                loop {
                    let v = mt.next_u32() & mask;
                    if v <= range {
                        return v as usize;
                    }
                }
            }
        }
    }

    /// A stratified resample: each task's runs drawn with replacement on their own.
    pub fn resample(&mut self, x: &Scores) -> Scores {
        let mut values = Vec::with_capacity(x.values.len());
        for _ in 0..x.runs {
            for t in 0..x.tasks {
                values.push(x.at(self.below(x.runs), t));
            }
        }
        Scores { values, ..*x }
    }
}

/// A statistic with its 95% percentile interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub point: f64,
    pub low: f64,
    pub high: f64,
}

/// `func` on `x` and on `reps` stratified resamples drawn from `indices`, as intervals (as
/// rliable's `get_interval_estimates` for one score matrix).
pub fn interval_estimates(
    x: &Scores,
    func: impl Fn(&Scores) -> Vec<f64>,
    reps: usize,
    indices: &mut Indices,
) -> Vec<Interval> {
    bootstrap(&func(x), reps, || func(&indices.resample(x)))
}

/// P(X > Y) on `x`, `y` and on `reps` resamples of both (x's indices drawn first).
pub fn improvement_estimate(
    x: &Scores,
    y: &Scores,
    reps: usize,
    indices: &mut Indices,
) -> Interval {
    let point = [probability_of_improvement(x, y)];
    bootstrap(&point, reps, || {
        let xb = indices.resample(x);
        vec![probability_of_improvement(&xb, &indices.resample(y))]
    })[0]
}

fn bootstrap(point: &[f64], reps: usize, mut draw: impl FnMut() -> Vec<f64>) -> Vec<Interval> {
    let mut stats: Vec<Vec<f64>> = vec![Vec::with_capacity(reps); point.len()];
    for _ in 0..reps {
        for (column, v) in stats.iter_mut().zip(draw()) {
            column.push(v);
        }
    }
    let alpha = (1.0 - 0.95) / 2.0;
    point
        .iter()
        .zip(stats)
        .map(|(p, mut column)| {
            column.sort_by(f64::total_cmp);
            Interval {
                point: *p,
                low: percentile(&column, 100.0 * alpha),
                high: percentile(&column, 100.0 * (1.0 - alpha)),
            }
        })
        .collect()
}

/// Method -> task -> seed -> score.
type MethodTaskSeedScores = BTreeMap<String, BTreeMap<String, BTreeMap<u64, f64>>>;

/// Final returns min-max normalized per task: min the untrained agents' mean return (the
/// step-0 evaluation of every job of the task), max the best method's mean final return.
/// Methods (in registry order) -> task -> seed -> score, over each env's Fig. 2 groups; and,
/// per task where some method ran in several settings, the labels of the groups taken, so
/// that a table can say which setting it holds.
pub fn normalized(
    catalog: &Catalog,
    points: &[CurvePoint],
) -> (MethodTaskSeedScores, BTreeMap<String, Vec<String>>) {
    let mut out = MethodTaskSeedScores::new();
    let mut taken = BTreeMap::new();
    for (env, points) in by_env(points) {
        let groups = groups_of(catalog, &points);
        let main = primary(&groups);
        if main.len() < groups.len() {
            taken.insert(
                env.to_string(),
                main.iter().map(|g| g.label.clone()).collect(),
            );
        }
        let starts: Vec<f64> = main
            .iter()
            .flat_map(|g| g.jobs.values().filter_map(|c| c.get(&0).copied()))
            .collect();
        let best = main
            .iter()
            .map(|g| {
                let f = g.finals();
                f.iter().sum::<f64>() / f.len() as f64
            })
            .fold(f64::NEG_INFINITY, f64::max);
        if starts.is_empty() || !best.is_finite() {
            continue;
        }
        let min = starts.iter().sum::<f64>() / starts.len() as f64;
        if best <= min {
            continue;
        }
        for g in main {
            let scores = out
                .entry(g.method.clone())
                .or_default()
                .entry(env.to_string())
                .or_default();
            for (job, curve) in &g.jobs {
                if let Some(last) = curve.values().next_back() {
                    scores.insert(job.seed, (last - min) / (best - min));
                }
            }
        }
    }
    (out, taken)
}

/// A method's score matrix over `tasks`: the seeds it ran on every one of them.
fn matrix(by_task: &BTreeMap<String, BTreeMap<u64, f64>>, tasks: &[String]) -> Option<Scores> {
    let columns: Vec<&BTreeMap<u64, f64>> = tasks
        .iter()
        .map(|t| by_task.get(t))
        .collect::<Option<_>>()?;
    let seeds: Vec<u64> = columns[0]
        .keys()
        .filter(|s| columns.iter().all(|c| c.contains_key(s)))
        .copied()
        .collect();
    if seeds.is_empty() {
        return None;
    }
    let rows: Vec<Vec<f64>> = seeds
        .iter()
        .map(|s| columns.iter().map(|c| c[s]).collect())
        .collect();
    Some(Scores::from_rows(&rows))
}

/// One task set's statistics: every method that ran all of its tasks.
pub struct TaskSet {
    pub tasks: Vec<String>,
    /// (method, runs, aggregates with intervals).
    pub methods: Vec<(String, usize, Vec<Interval>)>,
    /// (other method, P(claimant > other)), the claimant SAVO in the paper.
    pub improvement: Vec<(String, Interval)>,
    /// (method, profile at each tau).
    pub profiles: Vec<(String, Vec<Interval>)>,
    pub taus: Vec<f64>,
    /// (task, the groups taken) for its tasks where some method ran in several settings.
    pub taken: Vec<(String, Vec<String>)>,
}

/// Fig. 7's larger action sets: the paper's Fig. 4c normalizes over Fig. 2's tasks only.
const ACTION_SET_SIZES_ONLY: [&str; 2] = ["recsim-100k", "recsim-500k"];

/// The statistics over every task (Fig. 7's larger RecSims aside, where other tasks exist),
/// and over the tasks every method ran where that is fewer; the probabilities of improvement
/// are `claimant`'s over each other method.
pub fn task_sets(
    catalog: &Catalog,
    points: &[CurvePoint],
    exact: bool,
    claimant: &str,
) -> Vec<TaskSet> {
    let (mut scores, taken) = normalized(catalog, points);
    let fig2 = |t: &String| !ACTION_SET_SIZES_ONLY.contains(&t.as_str());
    if scores.values().any(|m| m.keys().any(fig2)) {
        for by_task in scores.values_mut() {
            by_task.retain(|t, _| fig2(t));
        }
        scores.retain(|_, by_task| !by_task.is_empty());
    }
    let mut methods: Vec<&String> = scores.keys().collect();
    methods.sort_by_key(|m| catalog.method_rank(m));
    let all: Vec<String> = {
        let mut t: Vec<String> = scores.values().flat_map(|m| m.keys().cloned()).collect();
        t.sort();
        t.dedup();
        t
    };
    let common: Vec<String> = all
        .iter()
        .filter(|t| scores.values().all(|m| m.contains_key(*t)))
        .cloned()
        .collect();
    let mut sets = vec![all.clone()];
    if !common.is_empty() && common != all {
        sets.push(common);
    }
    sets.into_iter()
        .map(|tasks| {
            let matrices: Vec<(String, Scores)> = methods
                .iter()
                .filter_map(|m| matrix(&scores[*m], &tasks).map(|x| ((*m).clone(), x)))
                .collect();
            let max = matrices
                .iter()
                .flat_map(|(_, x)| x.values.iter().copied())
                .fold(1.0, f64::max);
            let taus: Vec<f64> = (0..=40).map(|i| max * i as f64 / 40.0).collect();
            // One stream per call, over the methods in order, as rliable after np.random.seed.
            let mut indices = Indices::new(exact, SEED);
            let methods_out = matrices
                .iter()
                .map(|(m, x)| {
                    (
                        m.clone(),
                        x.runs,
                        interval_estimates(x, aggregates, AGGREGATE_REPS, &mut indices),
                    )
                })
                .collect();
            let mut indices = Indices::new(exact, SEED);
            let profiles = matrices
                .iter()
                .map(|(m, x)| {
                    (
                        m.clone(),
                        interval_estimates(x, |s| profile(s, &taus), PROFILE_REPS, &mut indices),
                    )
                })
                .collect();
            let mut indices = Indices::new(exact, SEED);
            let improvement = match matrices.iter().find(|(m, _)| m == claimant) {
                Some((_, savo)) => matrices
                    .iter()
                    .filter(|(m, _)| m != claimant)
                    .map(|(m, x)| {
                        (
                            m.clone(),
                            improvement_estimate(savo, x, AGGREGATE_REPS, &mut indices),
                        )
                    })
                    .collect(),
                None => Vec::new(),
            };
            let taken = tasks
                .iter()
                .filter_map(|t| taken.get(t).map(|labels| (t.clone(), labels.clone())))
                .collect();
            TaskSet {
                tasks,
                methods: methods_out,
                improvement,
                profiles,
                taus,
                taken,
            }
        })
        .collect()
}

/// Writes `aggregates.md`, `aggregates.csv` and `fig4c_performance_profiles.svg`.
pub fn render(
    catalog: &Catalog,
    points: &[CurvePoint],
    exact: bool,
    claimant: &str,
    out: &Path,
    figures: &mut Figures,
) -> Result<()> {
    let sets = task_sets(catalog, points, exact, claimant);
    if sets.iter().all(|s| s.methods.is_empty()) {
        figures.skipped(
            "aggregates.md, fig4c_performance_profiles.svg",
            "needs final returns above the untrained agents' on some task",
        );
        return Ok(());
    }
    let generator = if exact {
        "rliable's own indices (NumPy MT19937 seeded 42)"
    } else {
        "the crate's ChaCha8 seeded 42"
    };
    let mut md = format!(
        "Min-max normalized final returns (0: the untrained agents' mean return on the task, 1: \
         the best method's mean final return); stratified bootstrap over seeds, 95% percentile \
         intervals, {AGGREGATE_REPS} resamples from {generator}.\n"
    );
    let mut csv = String::from("tasks,method,statistic,point,low,high\n");
    for set in &sets {
        let tasks = set.tasks.join(" ");
        writeln!(md, "\n### Tasks: {}\n", set.tasks.join(", "))?;
        for (task, labels) in &set.taken {
            writeln!(
                md,
                "On {task} a method ran in several settings; these statistics take each \
                 method's Fig. 2 group: {} (every group is in `final_returns.md`).\n",
                labels.join(", ")
            )?;
        }
        writeln!(md, "| method | runs | {} |", AGGREGATES.join(" | "))?;
        writeln!(md, "|---|---|{}", "---|".repeat(AGGREGATES.len()))?;
        for (method, runs, values) in &set.methods {
            let cells: Vec<String> = values.iter().map(cell).collect();
            writeln!(md, "| {method} | {runs} | {} |", cells.join(" | "))?;
            for (name, v) in AGGREGATES.iter().zip(values) {
                writeln!(
                    csv,
                    "{tasks},{method},{name},{},{},{}",
                    v.point, v.low, v.high
                )?;
            }
        }
        if !set.improvement.is_empty() {
            writeln!(
                md,
                "\n| P({claimant} > method) | point [95% CI] |\n|---|---|"
            )?;
            for (other, v) in &set.improvement {
                writeln!(md, "| {other} | {} |", cell(v))?;
                writeln!(
                    csv,
                    "{tasks},{other},P({claimant} > method),{},{},{}",
                    v.point, v.low, v.high
                )?;
            }
        }
    }
    let (md_path, csv_path) = (out.join("aggregates.md"), out.join("aggregates.csv"));
    std::fs::write(&md_path, md).with_context(|| format!("writing {}", md_path.display()))?;
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    figures.written(md_path);
    figures.written(csv_path);
    let path = out.join("fig4c_performance_profiles.svg");
    draw_profiles(catalog, &path, &sets)?;
    let panels: Vec<String> = sets
        .iter()
        .map(|set| {
            let methods: Vec<&str> = set.profiles.iter().map(|(m, _)| m.as_str()).collect();
            format!("over {}: {}", set.tasks.join(", "), methods.join(", "))
        })
        .collect();
    figures.drawn(
        path,
        sets.len(),
        format!(
            "The fraction of runs whose normalized score exceeds tau, with 95% CI bands, {}.",
            panels.join("; ")
        ),
    );
    Ok(())
}

fn cell(v: &Interval) -> String {
    format!("{:.3} [{:.3}, {:.3}]", v.point, v.low, v.high)
}

fn draw_profiles(catalog: &Catalog, path: &Path, sets: &[TaskSet]) -> Result<()> {
    let width = 560 * sets.len() as u32;
    let heading = Title::fit(
        "Fig. 4c: performance profiles (fraction of runs above tau, 95% CI)",
        20.0,
        width,
    );
    let root = SVGBackend::new(path, (width, heading.height() + 430)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = heading.draw(&root)?;
    for (area, set) in root.split_evenly((1, sets.len())).iter().zip(sets) {
        let (body, key) = area.split_vertically(330);
        let tau_max = set.taus.last().copied().unwrap_or(1.0);
        let mut chart = ChartBuilder::on(&body)
            .caption(
                format!("tasks: {}", set.tasks.join(", ")),
                ("sans-serif", 13),
            )
            .margin(12)
            .x_label_area_size(34)
            .y_label_area_size(46)
            .build_cartesian_2d(0.0..tau_max, 0.0..1.02)?;
        chart
            .configure_mesh()
            .x_desc("normalized score tau")
            .y_desc("fraction of runs > tau")
            .x_label_formatter(&super::ticks::number)
            .y_label_formatter(&super::ticks::number)
            .light_line_style(super::curves::LIGHT_MESH)
            .draw()?;
        let mut legend = Vec::new();
        for (method, values) in &set.profiles {
            let style = LineStyle::of_method(catalog, method);
            let upper = set.taus.iter().zip(values).map(|(t, v)| (*t, v.high));
            let lower = set.taus.iter().zip(values).rev().map(|(t, v)| (*t, v.low));
            chart.draw_series(std::iter::once(Polygon::new(
                upper.chain(lower).collect::<Vec<_>>(),
                style.color.mix(0.12).filled(),
            )))?;
            style.path(
                &mut chart,
                set.taus
                    .iter()
                    .zip(values)
                    .map(|(t, v)| (*t, v.point))
                    .collect(),
            )?;
            legend.push((method.clone(), style));
        }
        super::curves::Legend::new(&legend, 560).draw(&key)?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_pairwise_sum_keeps_numpys_order() {
        let a: Vec<f64> = (0..300)
            .map(|i| 0.1 * i as f64 + 1e-3 / (i + 1) as f64)
            .collect();
        let naive: f64 = a.iter().sum();
        assert!((pairwise_sum(&a) - naive).abs() < 1e-9);
        assert_eq!(pairwise_sum(&[1.0, 2.0, 3.0]), 6.0);
    }

    #[test]
    fn numpy_draws_reject_above_the_mask() {
        // RandomState(42).randint(0, 5, size=10), from the fixtures.
        let mut indices = Indices::new(true, 42);
        let drawn: Vec<usize> = (0..10).map(|_| indices.below(5)).collect();
        assert_eq!(drawn, [3, 4, 2, 4, 4, 1, 2, 2, 2, 4]);
        // n = 1 takes no draw.
        let mut a = Indices::new(true, 42);
        a.below(1);
        assert_eq!(a.below(5), 3);
    }

    #[test]
    fn statistics_of_a_small_matrix() {
        let x = Scores::from_rows(&[vec![0.0, 1.0], vec![0.5, 2.0]]);
        assert_eq!(task_mean(&x), 0.875);
        assert_eq!(median(&x), 0.875);
        assert_eq!(iqm(&x), 0.75);
        assert_eq!(optimality_gap(&x), 1.0 - 2.5 / 4.0);
        assert_eq!(profile(&x, &[0.0, 1.0]), [0.75, 0.25]);
        let y = Scores::from_rows(&[vec![0.5, 0.0], vec![0.5, 0.0]]);
        // Task 0: 0 < 0.5, 0.5 = 0.5 -> 0.25 of 1 + 0.5; task 1: both above -> 1.
        assert_eq!(probability_of_improvement(&x, &y), (0.25 + 1.0) / 2.0);
        assert_eq!(probability_of_improvement(&x, &x), 0.5);
    }

    #[test]
    fn percentile_interpolates_as_numpy() {
        let s: Vec<f64> = (0..11).map(f64::from).collect();
        assert!((percentile(&s, 2.5) - 0.25).abs() < 1e-12);
        assert!((percentile(&s, 97.5) - 9.75).abs() < 1e-12);
        assert_eq!(percentile(&s, 100.0), 10.0);
    }
}
