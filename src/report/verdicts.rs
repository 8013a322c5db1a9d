//! The verdict rule of `docs/results/index.md`, applied: per env, each SAVO group against each
//! other method's group in the same setting (`curves::counterpart`; with one group per
//! method, Fig. 2's comparison), the difference of final-return means with its bootstrap
//! interval, the permutation test's p beside it and the verdict they give together
//! (`stats::Verdict`). `verdicts.md` and `verdicts.csv`.

use super::curves::{Group, by_env, counterpart, groups_of, method_rank};
use super::stats::{
    ALPHA, Estimate, PERMUTATION_DRAWS, Permutation, Verdict, difference_ci, permutation_test,
};
use crate::store::CurvePoint;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The method whose ordering over the others the paper claims.
const CLAIMANT: &str = "savo";

/// SAVO against one other method on one env.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub env: String,
    /// The two groups' labels, SAVO's first.
    pub savo: String,
    pub other: String,
    pub seeds: (usize, usize),
    /// mean(SAVO) - mean(other) of the final returns.
    pub difference: Estimate,
    pub test: Permutation,
    pub verdict: Verdict,
}

/// Every env's comparisons: each SAVO group against the other methods in the order of their
/// looks.
pub fn comparisons(points: &[CurvePoint]) -> Vec<Comparison> {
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
            let ours = savo.finals();
            for method in &others {
                let theirs: Vec<&Group> = groups.iter().filter(|g| g.method == *method).collect();
                let Some(other) = counterpart(savo, &theirs) else {
                    continue;
                };
                let theirs = other.finals();
                let difference = difference_ci(&ours, &theirs, 0);
                let test = permutation_test(&ours, &theirs, 0);
                out.push(Comparison {
                    env: env.to_string(),
                    savo: savo.label.clone(),
                    other: other.label.clone(),
                    seeds: (ours.len(), theirs.len()),
                    difference,
                    test,
                    verdict: Verdict::of(&difference, &test),
                });
            }
        }
    }
    out
}

/// `verdicts.md` and `verdicts.csv` in `out`, where some env has SAVO and another method.
pub fn render(points: &[CurvePoint], out: &Path) -> Result<Vec<PathBuf>> {
    let rows = comparisons(points);
    if rows.is_empty() {
        return Ok(Vec::new());
    }
    let mut md = format!(
        "SAVO against each method, per env (each SAVO group against the other method's group \
         in the same setting): the difference of \
         mean final returns [95% percentile-bootstrap CI, seeds resampled per method] and the \
         two-sided permutation test of that difference (exact over every split up to 10 v 10, \
         else {PERMUTATION_DRAWS} random splits). **reproduced**: the interval above zero and \
         p < {ALPHA}; **not reproduced**: the interval below zero and p < {ALPHA}; anything \
         else **inconclusive**.\n\n\
         | env | SAVO | method | seeds | SAVO - method | permutation p | verdict |\n\
         |---|---|---|---|---|---|---|\n"
    );
    let mut csv = String::from(
        "env,savo,method,savo_seeds,method_seeds,difference,low,high,p,exact,verdict\n",
    );
    for r in &rows {
        let d = &r.difference;
        let exactness = if r.test.exact { "exact" } else { "sampled" };
        writeln!(
            md,
            "| {} | {} | {} | {} v {} | {:+.3} [{:+.3}, {:+.3}] | {:.4} ({exactness}) | {} |",
            r.env,
            r.savo,
            r.other,
            r.seeds.0,
            r.seeds.1,
            d.mean,
            d.low,
            d.high,
            r.test.p,
            r.verdict.as_str()
        )?;
        writeln!(
            csv,
            "{},\"{}\",\"{}\",{},{},{},{},{},{},{},{}",
            r.env,
            r.savo.replace('"', "\"\""),
            r.other.replace('"', "\"\""),
            r.seeds.0,
            r.seeds.1,
            d.mean,
            d.low,
            d.high,
            r.test.p,
            r.test.exact,
            r.verdict.as_str()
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

    /// Five seeds of `method` on `env`, each ending at `finals[seed]`.
    fn jobs(method: &str, env: &str, finals: [f64; 5]) -> Vec<CurvePoint> {
        let k = if method == "td3" { 1 } else { 3 };
        (0..5u64)
            .flat_map(|seed| {
                [(0, -1.0), (100, finals[seed as usize])].map(|(step, r)| CurvePoint {
                    job_key: format!("{method}-{env}-{seed}"),
                    method: method.into(),
                    env: env.into(),
                    seed,
                    config: json!({"list_len": k}),
                    step,
                    return_mean: r,
                })
            })
            .collect()
    }

    #[test]
    fn separated_seeds_reproduce_and_overlapping_ones_are_inconclusive() {
        let mut points = jobs("savo", "a", [11.0, 12.0, 13.0, 14.0, 15.0]);
        points.extend(jobs("td3", "a", [1.0, 2.0, 3.0, 4.0, 5.0]));
        points.extend(jobs("savo", "b", [1.0, 9.0, 3.0, 8.0, 5.0]));
        points.extend(jobs("td3", "b", [2.0, 7.0, 4.0, 6.0, 5.5]));
        points.extend(jobs("savo", "c", [1.0, 2.0, 3.0, 4.0, 5.0]));
        points.extend(jobs("ensemble", "c", [11.0, 12.0, 13.0, 14.0, 15.0]));
        let rows = comparisons(&points);
        let of = |env: &str| rows.iter().find(|r| r.env == env).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(of("a").verdict, Verdict::Reproduced);
        assert_eq!(of("a").test.p, 2.0 / 252.0);
        assert_eq!(of("a").difference.mean, 10.0);
        assert_eq!(of("b").verdict, Verdict::Inconclusive);
        assert_eq!(of("c").verdict, Verdict::NotReproduced);
        assert_eq!(of("c").other, "ensemble");
        let dir = tempfile::tempdir().unwrap();
        let written = render(&points, dir.path()).unwrap();
        let md = std::fs::read_to_string(&written[0]).unwrap();
        assert!(md.contains("| a | savo | td3 | 5 v 5 | +10.000 ["), "{md}");
        assert!(md.contains("0.0079 (exact) | reproduced |"), "{md}");
    }
}
