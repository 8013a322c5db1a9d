//! The verdict rule of `docs/results/index.md`, applied to three kinds of comparison, each on
//! final returns: per env, each SAVO group against each other method's group in the same
//! setting (`curves::counterpart`; with one group per method, Fig. 2's comparison); each
//! method's groups that differ in one key, against each other (a remedy against the default,
//! an end epsilon against another); and each list against its own actor 0 alone
//! (`return_actor0`, Fig. 4b). The difference of means with its bootstrap interval, the
//! permutation test's p beside it and the verdict they give together (`stats::Verdict`).
//! `verdicts.md` and `verdicts.csv`.

use super::curves::{Group, by_env, counterpart, groups_of, method_rank, setting, varying_keys};
use super::stats::{
    ALPHA, Estimate, PERMUTATION_DRAWS, Permutation, Verdict, difference_ci, permutation_test,
};
use crate::agent::reads_key;
use crate::config::same_value;
use crate::store::CurvePoint;
use anyhow::{Context, Result};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The method whose ordering over the others the paper claims.
const CLAIMANT: &str = "savo";

/// What a comparison sets against what.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// SAVO against another method (the paper claims SAVO ahead).
    Method,
    /// One method's group against its group that differs in one key (no claim either way).
    Setting,
    /// A list against its own actor 0 alone (the paper's Fig. 4b claims the list ahead).
    Actor0,
}

impl Kind {
    fn as_str(self) -> &'static str {
        match self {
            Self::Method => "method",
            Self::Setting => "setting",
            Self::Actor0 => "actor0",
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

/// One group against another on one env: the left side's final returns minus the right's.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub env: String,
    pub kind: Kind,
    /// The two sides' labels, the claimant's (or the changed setting's) first.
    pub left: String,
    pub right: String,
    pub seeds: (usize, usize),
    /// mean(left) - mean(right) of the final returns.
    pub difference: Estimate,
    pub test: Permutation,
    pub verdict: Verdict,
}

impl Comparison {
    fn of(
        env: &str,
        kind: Kind,
        (left, ours): (String, Vec<f64>),
        (right, theirs): (String, Vec<f64>),
    ) -> Self {
        let difference = difference_ci(&ours, &theirs, 0);
        let test = permutation_test(&ours, &theirs, 0);
        Self {
            env: env.to_string(),
            kind,
            left,
            right,
            seeds: (ours.len(), theirs.len()),
            difference,
            test,
            verdict: Verdict::of(&difference, &test),
        }
    }
}

/// Every env's comparisons: SAVO against the other methods in the order of their looks, then
/// the settings of each method, then each list against its actor 0 (`actor0`: the
/// `return_actor0` curves).
pub fn comparisons(points: &[CurvePoint], actor0: &[CurvePoint]) -> Vec<Comparison> {
    let alone = by_env(actor0);
    let mut out = Vec::new();
    for (env, points) in by_env(points) {
        let groups = groups_of(&points);
        let mut others: Vec<&str> = groups
            .iter()
            .map(|g| g.method.as_str())
            .filter(|m| *m != CLAIMANT)
            .collect();
        others.sort_by_key(|m| method_rank(m));
        others.dedup();
        for savo in groups.iter().filter(|g| g.method == CLAIMANT) {
            for method in &others {
                let theirs: Vec<&Group> = groups.iter().filter(|g| g.method == *method).collect();
                if let Some(other) = counterpart(savo, &theirs) {
                    out.push(Comparison::of(env, Kind::Method, sided(savo), sided(other)));
                }
            }
        }
        out.extend(settings(env, &groups));
        let alone = alone.get(env).map(|p| groups_of(p)).unwrap_or_default();
        for list in &groups {
            let first = alone
                .iter()
                .find(|a| a.method == list.method && a.config == list.config);
            if let Some(first) = first {
                // The list's side takes the jobs that stored actor 0 alone, and only those.
                let left = (list.label.clone(), list.finals_shared_with(first));
                let right = (format!("{} actor 0 alone", list.label), first.finals());
                out.push(Comparison::of(env, Kind::Actor0, left, right));
            }
        }
    }
    out
}

/// A group's label and final returns.
fn sided(group: &Group) -> (String, Vec<f64>) {
    (group.label.clone(), group.finals())
}

/// Each pair of one method's groups that differ in exactly one key the method or the task
/// reads: the group away from the key's default against the other, or else the higher value
/// against the lower.
fn settings(env: &str, groups: &[Group]) -> Vec<Comparison> {
    let defaults = crate::catalog::schema().default_map();
    let mut out = Vec::new();
    for (i, a) in groups.iter().enumerate() {
        for b in &groups[i + 1..] {
            if a.method != b.method {
                continue;
            }
            let keys: Vec<String> = varying_keys(&[&a.config, &b.config])
                .into_iter()
                .filter(|k| reads_key(&a.method, env, k))
                .collect();
            let [key] = keys.as_slice() else { continue };
            let (va, vb) = (
                setting(&a.config, key, &defaults),
                setting(&b.config, key, &defaults),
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
                Kind::Setting,
                sided(changed),
                sided(base),
            ));
        }
    }
    out
}

/// `verdicts.md` and `verdicts.csv` in `out`, where some env has a comparison.
pub fn render(points: &[CurvePoint], actor0: &[CurvePoint], out: &Path) -> Result<Vec<PathBuf>> {
    let rows = comparisons(points, actor0);
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let mut md = format!(
        "Each comparison is of mean final returns: the difference [95% percentile-bootstrap \
         CI, seeds resampled per side] and the two-sided permutation test of that difference \
         (exact over every split up to 10 v 10, else {PERMUTATION_DRAWS} random splits). A \
         difference is called only when the interval is clear of zero and p < {ALPHA}: \
         **reproduced** (or **higher**) above zero, **not reproduced** (or **lower**) below, \
         anything else **inconclusive**.\n"
    );
    let sections = [
        (
            Kind::Method,
            "SAVO against each method (each SAVO group against the other method's group in the \
             same setting)",
            ["SAVO", "method", "SAVO - method"],
        ),
        (
            Kind::Setting,
            "Settings: each method's groups that differ in one key (the changed value against \
             the default, or the higher value against the lower)",
            ["changed", "against", "changed - against"],
        ),
        (
            Kind::Actor0,
            "The list against its own actor 0 alone (Fig. 4b; `return_actor0` at the same \
             evaluation of the same jobs, those that stored it, tested as two samples)",
            ["list", "actor 0", "list - actor 0"],
        ),
    ];
    for (kind, title, [left, right, difference]) in sections {
        let mut of_kind = rows.iter().filter(|r| r.kind == kind).peekable();
        if of_kind.peek().is_none() {
            continue;
        }
        write!(
            md,
            "\n### {title}\n\n| env | {left} | {right} | seeds | {difference} | permutation p | verdict |\n\
             |---|---|---|---|---|---|---|\n"
        )?;
        for r in of_kind {
            let d = &r.difference;
            let exactness = if r.test.exact { "exact" } else { "sampled" };
            writeln!(
                md,
                "| {} | {} | {} | {} v {} | {:+.3} [{:+.3}, {:+.3}] | {:.4} ({exactness}) | {} |",
                r.env,
                r.left,
                r.right,
                r.seeds.0,
                r.seeds.1,
                d.mean,
                d.low,
                d.high,
                r.test.p,
                kind.word(r.verdict)
            )?;
        }
    }
    let mut csv = String::from(
        "env,kind,left,right,left_seeds,right_seeds,difference,low,high,p,exact,verdict\n",
    );
    for r in &rows {
        let d = &r.difference;
        writeln!(
            csv,
            "{},{},\"{}\",\"{}\",{},{},{},{},{},{},{},{}",
            r.env,
            r.kind.as_str(),
            r.left.replace('"', "\"\""),
            r.right.replace('"', "\"\""),
            r.seeds.0,
            r.seeds.1,
            d.mean,
            d.low,
            d.high,
            r.test.p,
            r.test.exact,
            r.kind.word(r.verdict)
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
        let mut points = jobs("savo", "a", [11.0, 12.0, 13.0, 14.0, 15.0]);
        points.extend(jobs("td3", "a", [1.0, 2.0, 3.0, 4.0, 5.0]));
        points.extend(jobs("savo", "b", [1.0, 9.0, 3.0, 8.0, 5.0]));
        points.extend(jobs("td3", "b", [2.0, 7.0, 4.0, 6.0, 5.5]));
        points.extend(jobs("savo", "c", [1.0, 2.0, 3.0, 4.0, 5.0]));
        points.extend(jobs("ensemble", "c", [11.0, 12.0, 13.0, 14.0, 15.0]));
        let rows = comparisons(&points, &[]);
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
        let written = render(&points, &[], dir.path()).unwrap();
        let md = std::fs::read_to_string(&written[0]).unwrap();
        assert!(md.contains("| a | savo | td3 | 5 v 5 | +10.000 ["), "{md}");
        assert!(md.contains("0.0079 (exact) | reproduced |"), "{md}");
        assert!(
            !md.contains("### Settings"),
            "no method ran in two settings: {md}"
        );
    }

    /// A method in two settings that differ in one key is compared changed against default,
    /// and a list against its actor 0 where the jobs recorded it; a third group differing in
    /// two keys is compared with neither.
    #[test]
    fn settings_and_actor_0_are_compared_under_the_same_rule() {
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
        let actor0 = jobs_in("savo", "a", q1, [21.0, 22.0, 23.0, 24.0, 25.0]);
        let rows = comparisons(&points, &actor0);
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
        let written = render(&points, &actor0, dir.path()).unwrap();
        let md = std::fs::read_to_string(&written[0]).unwrap();
        assert!(
            md.contains("### Settings") && md.contains("| higher |"),
            "{md}"
        );
        assert!(md.contains("### The list against its own actor 0"), "{md}");
        let csv = std::fs::read_to_string(&written[1]).unwrap();
        assert!(csv.lines().any(|l| l.starts_with("a,actor0,")), "{csv}");
    }
}
