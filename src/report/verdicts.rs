//! The verdict rule of `docs/results/index.md`, applied to four kinds of comparison, per env:
//! each SAVO group against each other method's group in the same setting
//! (`curves::counterpart`, and at one value of every key both read; with one group per
//! method, Fig. 2's comparison); each method's
//! groups that differ in one key, against each other (a remedy against the default, an end
//! epsilon against another); each list against its own actor 0 alone (`return_actor0`, Fig.
//! 4b), all three on final returns; and SAVO's Q improvement against each other method's
//! (Fig. 4a), measured three ways (`Measure`). The difference of means with its bootstrap
//! interval, the permutation test's p beside it and the verdict they give together
//! (`stats::Verdict`). `verdicts.md` and `verdicts.csv`.

use super::curves::{Group, by_env, counterpart, groups_of, read_alike, setting, varying_keys};
use super::stats::{
    ALPHA, Estimate, PERMUTATION_DRAWS, Permutation, Verdict, difference_ci, mean, permutation_test,
};
use crate::catalog::Catalog;
use crate::config::same_value;
use crate::store::CurvePoint;
use anyhow::{Context, Result};
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What a comparison sets against what.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// SAVO against another method (the paper claims SAVO ahead).
    Method,
    /// One method's group against its group that differs in one key (no claim either way).
    Setting,
    /// A list against its own actor 0 alone (the paper's Fig. 4b claims the list ahead).
    Actor0,
    /// SAVO's Q improvement against another method's (the paper's Fig. 4a claims SAVO's
    /// larger than that of sampling near one action).
    QImprovement,
}

impl Kind {
    fn as_str(self) -> &'static str {
        match self {
            Self::Method => "method",
            Self::Setting => "setting",
            Self::Actor0 => "actor0",
            Self::QImprovement => "q_improvement",
        }
    }

    /// The verdict in this kind's words: a claim reproduced or not, or which side is higher.
    fn word(self, verdict: Verdict) -> &'static str {
        match (self, verdict) {
            (Self::Setting, Verdict::Reproduced) => "higher",
            (Self::Setting, Verdict::NotReproduced) => "lower",
            (_, verdict) => verdict.as_str(),
        }
    }
}

/// What is compared per job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measure {
    /// The return at the last evaluation.
    FinalReturn,
    /// `q_improvement` over the last window (the training rows since the evaluation before
    /// the last): the table's column.
    FinalImprovement,
    /// `q_improvement` averaged over every window of the run: the curve of Fig. 4a summed up,
    /// far less noisy than one window.
    MeanImprovement,
    /// The run's mean `q_improvement` over its mean |`q_a0`|: the improvement in units of the
    /// method's own Q1 at a_0, since each method measures it in its own critic (the authors'
    /// `max_Q_improvement_percent` divides row by row by the signed Q1(s, a_0)).
    RelativeImprovement,
}

impl Measure {
    fn as_str(self) -> &'static str {
        match self {
            Self::FinalReturn => "final return",
            Self::FinalImprovement => "Q improvement, last window",
            Self::MeanImprovement => "Q improvement, mean over the run",
            Self::RelativeImprovement => "Q improvement / mean abs Q1(s, a_0), over the run",
        }
    }
}

/// The per-job curves beside the returns that the comparisons read.
#[derive(Debug, Default)]
pub struct Diagnostics {
    /// `return_actor0`: each list's actor 0 alone (Fig. 4b).
    pub actor0: Vec<CurvePoint>,
    /// `q_improvement` (Fig. 4a).
    pub q_improvement: Vec<CurvePoint>,
    /// `q_a0`: the scale of `q_improvement` in each method's own critic.
    pub q_a0: Vec<CurvePoint>,
}

/// One group against another on one env: the left side's mean `measure` minus the right's.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub env: String,
    pub kind: Kind,
    pub measure: Measure,
    /// The two sides' labels, the claimant's (or the changed setting's) first.
    pub left: String,
    pub right: String,
    pub seeds: (usize, usize),
    /// mean(left) and mean(right) of `measure`.
    pub means: (f64, f64),
    /// mean(left) - mean(right) of `measure`.
    pub difference: Estimate,
    pub test: Permutation,
    pub verdict: Verdict,
}

impl Comparison {
    fn of(
        env: &str,
        (kind, measure): (Kind, Measure),
        (left, ours): (String, Vec<f64>),
        (right, theirs): (String, Vec<f64>),
    ) -> Self {
        let difference = difference_ci(&ours, &theirs, 0);
        let test = permutation_test(&ours, &theirs, 0);
        Self {
            env: env.to_string(),
            kind,
            measure,
            left,
            right,
            seeds: (ours.len(), theirs.len()),
            means: (mean(&ours), mean(&theirs)),
            difference,
            test,
            verdict: Verdict::of(&difference, &test),
        }
    }
}

/// Every env's comparisons: the `claimant` (SAVO in the paper) against the other methods in
/// the order of their looks, then the settings of each method, then each list against its
/// actor 0, then Fig. 4a.
pub fn comparisons(
    catalog: &Catalog,
    points: &[CurvePoint],
    diagnostics: &Diagnostics,
    claimant: &str,
) -> Vec<Comparison> {
    let alone = by_env(&diagnostics.actor0);
    let (improvement, scale) = (
        by_env(&diagnostics.q_improvement),
        by_env(&diagnostics.q_a0),
    );
    let mut out = Vec::new();
    for (env, points) in by_env(points) {
        let groups = groups_of(catalog, &points);
        for (savo, other) in rivals(&groups, claimant) {
            out.push(Comparison::of(
                env,
                (Kind::Method, Measure::FinalReturn),
                sided(savo),
                sided(other),
            ));
        }
        out.extend(settings(env, &groups));
        let alone = groups_in(catalog, &alone, env);
        for list in &groups {
            let first = alone
                .iter()
                .find(|a| a.method == list.method && a.config == list.config);
            if let Some(first) = first {
                // The list's side takes the jobs that stored actor 0 alone, and only those.
                let left = (list.label.clone(), list.finals_shared_with(first));
                let right = (format!("{} actor 0 alone", list.label), first.finals());
                out.push(Comparison::of(
                    env,
                    (Kind::Actor0, Measure::FinalReturn),
                    left,
                    right,
                ));
            }
        }
        out.extend(q_improvement(
            env,
            &groups_in(catalog, &improvement, env),
            &groups_in(catalog, &scale, env),
            claimant,
        ));
    }
    out
}

/// Each of the claimant's groups with each other method's group in the same setting, the
/// others in the order of their looks. A pair that differs in a key both methods read is left
/// out: SAVO with LayerNorm against TD3 without it would credit the method with the setting.
fn rivals<'g, 'a>(groups: &'g [Group<'a>], claimant: &str) -> Vec<(&'g Group<'a>, &'g Group<'a>)> {
    let mut others: Vec<&str> = groups
        .iter()
        .map(|g| g.method.as_str())
        .filter(|m| *m != claimant)
        .collect();
    if let Some(catalog) = groups.first().map(|g| g.catalog) {
        others.sort_by_key(|m| catalog.method_rank(m));
    }
    others.dedup();
    let mut pairs = Vec::new();
    for savo in groups.iter().filter(|g| g.method == claimant) {
        for method in &others {
            let theirs: Vec<&Group> = groups.iter().filter(|g| g.method == *method).collect();
            if let Some(other) = counterpart(savo, &theirs).filter(|o| read_alike(savo, o)) {
                pairs.push((savo, other));
            }
        }
    }
    pairs
}

/// Fig. 4a: the claimant's `q_improvement` against each other method's, over the last window,
/// over the whole run, and over the run relative to |`q_a0`| where both sides stored it
/// (`scale`).
fn q_improvement(
    env: &str,
    improvement: &[Group],
    scale: &[Group],
    claimant: &str,
) -> Vec<Comparison> {
    let relative = |group: &Group| -> Vec<f64> {
        let Some(scale) = scale
            .iter()
            .find(|s| s.method == group.method && s.config == group.config)
        else {
            return Vec::new();
        };
        let run_mean = |curve: &BTreeMap<u64, f64>, f: fn(f64) -> f64| {
            mean(&curve.values().map(|v| f(*v)).collect::<Vec<_>>())
        };
        group
            .jobs
            .iter()
            .filter_map(|(key, curve)| {
                let at_a0 = scale.jobs.get(key)?;
                Some(run_mean(curve, |q| q) / run_mean(at_a0, f64::abs))
            })
            .filter(|r| r.is_finite())
            .collect()
    };
    let mut out = Vec::new();
    for (savo, other) in rivals(improvement, claimant) {
        let mut push = |measure, ours: Vec<f64>, theirs: Vec<f64>| {
            if !ours.is_empty() && !theirs.is_empty() {
                out.push(Comparison::of(
                    env,
                    (Kind::QImprovement, measure),
                    (savo.label.clone(), ours),
                    (other.label.clone(), theirs),
                ));
            }
        };
        push(Measure::FinalImprovement, savo.finals(), other.finals());
        push(
            Measure::MeanImprovement,
            savo.run_means(),
            other.run_means(),
        );
        push(
            Measure::RelativeImprovement,
            relative(savo),
            relative(other),
        );
    }
    out
}

/// The groups of `env`'s points in `map` (none where it has none).
fn groups_in<'a>(
    catalog: &'a Catalog,
    map: &BTreeMap<&str, Vec<&'a CurvePoint>>,
    env: &str,
) -> Vec<Group<'a>> {
    map.get(env)
        .map(|p| groups_of(catalog, p))
        .unwrap_or_default()
}

/// A group's label and final returns.
fn sided(group: &Group) -> (String, Vec<f64>) {
    (group.label.clone(), group.finals())
}

/// Each pair of one method's groups that differ in exactly one key the method or the task
/// reads: the group away from the key's default against the other, or else the higher value
/// against the lower.
fn settings(env: &str, groups: &[Group]) -> Vec<Comparison> {
    let mut out = Vec::new();
    for (i, a) in groups.iter().enumerate() {
        for b in &groups[i + 1..] {
            if a.method != b.method {
                continue;
            }
            let defaults = a.catalog.defaults();
            let keys: Vec<String> = varying_keys(defaults, &[&a.config, &b.config])
                .into_iter()
                .filter(|k| a.catalog.reads_key(&a.method, env, k))
                .collect();
            let [key] = keys.as_slice() else { continue };
            let (va, vb) = (
                setting(&a.config, key, defaults),
                setting(&b.config, key, defaults),
            );
            let at_default = |v: &Value| defaults.get(key).is_some_and(|d| same_value(d, v));
            let a_first = match (at_default(&va), at_default(&vb)) {
                (false, true) => true,
                (true, false) => false,
                _ => match (va.as_f64(), vb.as_f64()) {
                    (Some(x), Some(y)) => x > y,
                    _ => va.to_string().cmp(&vb.to_string()).is_gt(),
                },
            };
            let (changed, base) = if a_first { (a, b) } else { (b, a) };
            out.push(Comparison::of(
                env,
                (Kind::Setting, Measure::FinalReturn),
                sided(changed),
                sided(base),
            ));
        }
    }
    out
}

/// `verdicts.md` and `verdicts.csv` in `out`, where some env has a comparison.
pub fn render(
    catalog: &Catalog,
    points: &[CurvePoint],
    diagnostics: &Diagnostics,
    claimant: &str,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let rows = comparisons(catalog, points, diagnostics, claimant);
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let mut md = format!(
        "Each comparison is of means over seeds (of final returns unless a measure is named): \
         the difference [95% percentile-bootstrap CI, seeds resampled per side] and the two-sided permutation test of that difference \
         (exact over every split up to 10 v 10, else {PERMUTATION_DRAWS} random splits). A \
         difference is called only when the interval is clear of zero and p < {ALPHA}: \
         **reproduced** (or **higher**) above zero, **not reproduced** (or **lower**) below, \
         anything else **inconclusive**.\n"
    );
    let versus = format!("{claimant} - method");
    let sections = [
        (
            Kind::Method,
            format!(
                "{claimant} against each method (each {claimant} group against the other \
                 method's group in the same setting; none where they differ in a key both read)"
            ),
            [claimant, "method", &versus],
        ),
        (
            Kind::Setting,
            "Settings: each method's groups that differ in one key (the changed value against \
             the default, or the higher value against the lower)"
                .to_string(),
            ["changed", "against", "changed - against"],
        ),
        (
            Kind::Actor0,
            "The list against its own actor 0 alone (Fig. 4b; `return_actor0` at the same \
             evaluation of the same jobs, those that stored it, tested as two samples)"
                .to_string(),
            ["list", "actor 0", "list - actor 0"],
        ),
        (
            Kind::QImprovement,
            format!(
                "Fig. 4a: {claimant}'s Q improvement against each method's (Q1(s, executed) - \
                 Q1(s, a_0) over training rows, each method in its own critic; the relative \
                 measure divides by the run's mean absolute Q1(s, a_0))"
            ),
            [claimant, "method", &versus],
        ),
    ];
    for (kind, title, [left, right, difference]) in sections {
        let mut of_kind = rows.iter().filter(|r| r.kind == kind).peekable();
        if of_kind.peek().is_none() {
            continue;
        }
        // Fig. 4a names its measure and each side's mean; the others compare final returns.
        let measured = kind == Kind::QImprovement;
        let (head, rule) = if measured {
            (
                format!("measure | {left} | {right} | {left} mean | {right} mean"),
                "---|---|---|---|---",
            )
        } else {
            (format!("{left} | {right}"), "---|---")
        };
        write!(
            md,
            "\n### {title}\n\n| env | {head} | seeds | {difference} | permutation p | verdict |\n\
             |---|{rule}|---|---|---|---|\n"
        )?;
        for r in of_kind {
            let d = &r.difference;
            let exactness = if r.test.exact { "exact" } else { "sampled" };
            let sides = if measured {
                format!(
                    "{} | {} | {} | {:.4} | {:.4}",
                    r.measure.as_str(),
                    r.left,
                    r.right,
                    r.means.0,
                    r.means.1
                )
            } else {
                format!("{} | {}", r.left, r.right)
            };
            let precision = if measured { 4 } else { 3 };
            writeln!(
                md,
                "| {} | {sides} | {} v {} | {:+.p$} [{:+.p$}, {:+.p$}] | {:.4} ({exactness}) | {} |",
                r.env,
                r.seeds.0,
                r.seeds.1,
                d.mean,
                d.low,
                d.high,
                r.test.p,
                kind.word(r.verdict),
                p = precision,
            )?;
        }
    }
    let mut csv = String::from(
        "env,kind,measure,left,right,left_seeds,right_seeds,difference,low,high,p,exact,verdict,\
         left_mean,right_mean\n",
    );
    for r in &rows {
        let d = &r.difference;
        writeln!(
            csv,
            "{},{},\"{}\",\"{}\",\"{}\",{},{},{},{},{},{},{},{},{},{}",
            r.env,
            r.kind.as_str(),
            r.measure.as_str(),
            r.left.replace('"', "\"\""),
            r.right.replace('"', "\"\""),
            r.seeds.0,
            r.seeds.1,
            d.mean,
            d.low,
            d.high,
            r.test.p,
            r.test.exact,
            r.kind.word(r.verdict),
            r.means.0,
            r.means.1
        )?;
    }
    let mut written = Vec::new();
    for (name, text) in [("verdicts.md", md), ("verdicts.csv", csv)] {
        let path = out.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// Five seeds of `method` on `env` in `config`, each ending at `finals[seed]`.
    fn jobs_in(method: &str, env: &str, config: Value, finals: [f64; 5]) -> Vec<CurvePoint> {
        (0..5u64)
            .flat_map(|seed| {
                [(0, -1.0), (100, finals[seed as usize])].map(|(step, r)| CurvePoint {
                    job_key: format!("{method}-{env}-{config}-{seed}"),
                    method: method.into(),
                    env: env.into(),
                    seed,
                    config: config.clone(),
                    step,
                    return_mean: r,
                })
            })
            .collect()
    }

    fn jobs(method: &str, env: &str, finals: [f64; 5]) -> Vec<CurvePoint> {
        let k = if method == "td3" { 1 } else { 3 };
        jobs_in(method, env, json!({"list_len": k}), finals)
    }

    #[test]
    fn separated_seeds_reproduce_and_overlapping_ones_are_inconclusive() {
        let catalog = crate::catalog::Catalog::builtin();
        let mut points = jobs("savo", "a", [11.0, 12.0, 13.0, 14.0, 15.0]);
        points.extend(jobs("td3", "a", [1.0, 2.0, 3.0, 4.0, 5.0]));
        points.extend(jobs("savo", "b", [1.0, 9.0, 3.0, 8.0, 5.0]));
        points.extend(jobs("td3", "b", [2.0, 7.0, 4.0, 6.0, 5.5]));
        points.extend(jobs("savo", "c", [1.0, 2.0, 3.0, 4.0, 5.0]));
        points.extend(jobs("ensemble", "c", [11.0, 12.0, 13.0, 14.0, 15.0]));
        let rows = comparisons(&catalog, &points, &Diagnostics::default(), "savo");
        let of = |env: &str| rows.iter().find(|r| r.env == env).unwrap();
        assert_eq!(rows.len(), 3);
        assert!(rows.iter().all(|r| r.kind == Kind::Method));
        assert_eq!(of("a").verdict, Verdict::Reproduced);
        assert_eq!(of("a").test.p, 2.0 / 252.0);
        assert_eq!(of("a").difference.mean, 10.0);
        assert_eq!(of("b").verdict, Verdict::Inconclusive);
        assert_eq!(of("c").verdict, Verdict::NotReproduced);
        assert_eq!(of("c").right, "ensemble");
        let dir = tempfile::tempdir().unwrap();
        let written = render(
            &catalog,
            &points,
            &Diagnostics::default(),
            "savo",
            dir.path(),
        )
        .unwrap();
        let md = std::fs::read_to_string(&written[0]).unwrap();
        assert!(md.contains("| a | savo | td3 | 5 v 5 | +10.000 ["), "{md}");
        assert!(md.contains("### savo against each method"), "{md}");
        // Another claimant turns the comparisons round, and has none where it did not run.
        let theirs = comparisons(&catalog, &points, &Diagnostics::default(), "td3");
        assert_eq!(theirs.len(), 2);
        let a = theirs.iter().find(|r| r.env == "a").unwrap();
        assert_eq!((a.left.as_str(), a.right.as_str()), ("td3", "savo"));
        assert_eq!(a.difference.mean, -10.0);
        assert_eq!(a.verdict, Verdict::NotReproduced);
        assert!(md.contains("0.0079 (exact) | reproduced |"), "{md}");
        assert!(
            !md.contains("### Settings"),
            "no method ran in two settings: {md}"
        );
    }

    /// SAVO is compared with another method only in the setting of every key both read: with
    /// SAVO run with and without LayerNorm and savo-no-link only with it, the one comparison
    /// is of the two LayerNorm groups, and SAVO's default group has no rival.
    #[test]
    fn rivals_agree_on_every_key_both_read() {
        let catalog = crate::catalog::Catalog::builtin();
        let norm = json!({"list_len": 3, "actor_final_norm": true});
        let mut points = jobs_in("savo", "a", norm.clone(), [11.0, 12.0, 13.0, 14.0, 15.0]);
        points.extend(jobs_in(
            "savo",
            "a",
            json!({"list_len": 3}),
            [31.0, 32.0, 33.0, 34.0, 35.0],
        ));
        points.extend(jobs_in(
            "savo-no-link",
            "a",
            norm,
            [1.0, 2.0, 3.0, 4.0, 5.0],
        ));
        let rows = comparisons(&catalog, &points, &Diagnostics::default(), "savo");
        let methods: Vec<&Comparison> = rows.iter().filter(|r| r.kind == Kind::Method).collect();
        assert_eq!(methods.len(), 1, "{rows:?}");
        assert!(
            methods[0].left.contains("actor_final_norm=true"),
            "{rows:?}"
        );
        assert_eq!(methods[0].difference.mean, 10.0);
    }

    /// A comparison is a function of the seeds' values, not of the job keys: keys change with
    /// the key scheme (store::rekey), so the same runs under other keys give the same rows.
    #[test]
    fn comparisons_do_not_depend_on_job_keys() {
        let catalog = crate::catalog::Catalog::builtin();
        let mut points = jobs("savo", "a", [11.0, 2.0, 13.0, 4.0, 15.0]);
        points.extend(jobs("td3", "a", [1.0, 12.0, 3.0, 14.0, 5.0]));
        let rekeyed: Vec<CurvePoint> = points
            .iter()
            .map(|p| CurvePoint {
                // Reverses the keys' order within each group.
                job_key: format!("{}-{}", 9 - p.seed, p.method),
                ..p.clone()
            })
            .collect();
        let (before, after) = (
            comparisons(&catalog, &points, &Diagnostics::default(), "savo"),
            comparisons(&catalog, &rekeyed, &Diagnostics::default(), "savo"),
        );
        assert_eq!(before.len(), 1);
        assert_eq!(before, after);
    }

    /// A method in two settings that differ in one key is compared changed against default,
    /// and a list against its actor 0 where the jobs recorded it; a third group differing in
    /// two keys is compared with neither.
    #[test]
    fn settings_and_actor_0_are_compared_under_the_same_rule() {
        let catalog = crate::catalog::Catalog::builtin();
        let q1 = json!({"list_len": 3});
        let min_twin = json!({"list_len": 3, "selection_critic": "min_twin"});
        let both = json!({"list_len": 4, "selection_critic": "min_twin", "gamma": 0.5});
        let mut points = jobs_in(
            "savo",
            "a",
            min_twin.clone(),
            [11.0, 12.0, 13.0, 14.0, 15.0],
        );
        points.extend(jobs_in("savo", "a", q1.clone(), [1.0, 2.0, 3.0, 4.0, 5.0]));
        points.extend(jobs_in("savo", "a", both, [1.0, 2.0, 3.0, 4.0, 5.0]));
        let diagnostics = Diagnostics {
            actor0: jobs_in("savo", "a", q1, [21.0, 22.0, 23.0, 24.0, 25.0]),
            ..Diagnostics::default()
        };
        let rows = comparisons(&catalog, &points, &diagnostics, "savo");
        let settings: Vec<&Comparison> = rows.iter().filter(|r| r.kind == Kind::Setting).collect();
        assert_eq!(settings.len(), 1, "{rows:?}");
        assert!(
            settings[0].left.contains("selection_critic=min_twin"),
            "{:?}",
            settings[0]
        );
        assert!(
            settings[0].right.contains("selection_critic=q1"),
            "{:?}",
            settings[0]
        );
        assert_eq!(settings[0].difference.mean, 10.0);
        assert_eq!(Kind::Setting.word(settings[0].verdict), "higher");
        let alone: Vec<&Comparison> = rows.iter().filter(|r| r.kind == Kind::Actor0).collect();
        assert_eq!(alone.len(), 1, "{rows:?}");
        assert_eq!(alone[0].difference.mean, -20.0);
        assert_eq!(alone[0].verdict, Verdict::NotReproduced);
        assert!(alone[0].right.ends_with("actor 0 alone"), "{:?}", alone[0]);
        let dir = tempfile::tempdir().unwrap();
        let written = render(&catalog, &points, &diagnostics, "savo", dir.path()).unwrap();
        let md = std::fs::read_to_string(&written[0]).unwrap();
        assert!(
            md.contains("### Settings") && md.contains("| higher |"),
            "{md}"
        );
        assert!(md.contains("### The list against its own actor 0"), "{md}");
        let csv = std::fs::read_to_string(&written[1]).unwrap();
        assert!(csv.lines().any(|l| l.starts_with("a,actor0,")), "{csv}");
    }

    /// Fig. 4a compares SAVO's Q improvement with each method's over the last window, over the
    /// run and relative to |Q1(s, a_0)|, the last only where both sides stored `q_a0`: a larger
    /// raw improvement in a critic of larger values can be the smaller one relative to it.
    #[test]
    fn q_improvement_is_compared_raw_and_relative_to_q1_at_a0() {
        let catalog = crate::catalog::Catalog::builtin();
        let config = json!({"list_len": 3});
        let run = |method: &str, finals| jobs_in(method, "a", config.clone(), finals);
        let mut points = run("savo", [1.0; 5]);
        points.extend(run("wolpertinger", [1.0; 5]));
        points.extend(run("td3-sampling", [1.0; 5]));
        // Each curve is -1 at step 0 and the given value at step 100.
        let mut q_improvement = run("savo", [11.0, 12.0, 13.0, 14.0, 15.0]);
        q_improvement.extend(run("wolpertinger", [3.0, 4.0, 5.0, 6.0, 7.0]));
        q_improvement.extend(run("td3-sampling", [3.0, 4.0, 5.0, 6.0, 7.0]));
        let mut q_a0 = run("savo", [99.0; 5]);
        q_a0.extend(run("wolpertinger", [1.0; 5]));
        let diagnostics = Diagnostics {
            q_improvement,
            q_a0,
            ..Diagnostics::default()
        };
        let rows: Vec<Comparison> = comparisons(&catalog, &points, &diagnostics, "savo")
            .into_iter()
            .filter(|r| r.kind == Kind::QImprovement)
            .collect();
        let of = |right: &str, measure: Measure| {
            rows.iter()
                .find(|r| r.right == right && r.measure == measure)
                .unwrap_or_else(|| panic!("no {right} {measure:?} in {rows:?}"))
        };
        assert_eq!(rows.len(), 5, "{rows:?}");
        let last = of("wolpertinger", Measure::FinalImprovement);
        assert_eq!(
            (last.difference.mean, last.verdict),
            (8.0, Verdict::Reproduced)
        );
        let run_mean = of("wolpertinger", Measure::MeanImprovement);
        assert_eq!(run_mean.means, (6.0, 2.0));
        // SAVO: run means 5..7 over a mean |Q1(s, a_0)| of 50; wolpertinger: 1..3 over 1.
        let relative = of("wolpertinger", Measure::RelativeImprovement);
        assert!((relative.means.0 - 0.12).abs() < 1e-12, "{relative:?}");
        assert_eq!(relative.verdict, Verdict::NotReproduced);
        assert_eq!(relative.test.p, 2.0 / 252.0);
        assert!(
            rows.iter()
                .all(|r| !(r.right == "td3-sampling" && r.measure == Measure::RelativeImprovement)),
            "td3-sampling stored no q_a0: {rows:?}"
        );
        let dir = tempfile::tempdir().unwrap();
        let written = render(&catalog, &points, &diagnostics, "savo", dir.path()).unwrap();
        let md = std::fs::read_to_string(&written[0]).unwrap();
        assert!(md.contains("### Fig. 4a"), "{md}");
        assert!(
            md.contains("| a | Q improvement / mean abs Q1(s, a_0), over the run | savo | wolpertinger | 0.1200 | 2.0000 | 5 v 5 |"),
            "{md}"
        );
        let csv = std::fs::read_to_string(&written[1]).unwrap();
        assert!(
            csv.lines()
                .any(|l| l.starts_with("a,q_improvement,\"Q improvement, mean over the run\",")),
            "{csv}"
        );
    }
}
