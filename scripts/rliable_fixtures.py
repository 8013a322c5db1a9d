#!/usr/bin/env python3
"""Reference fixtures from rliable for the Rust stratified-bootstrap code.

Reference check only, never in the product's path. Pinned environment (Python 3.11.7):

    rliable==1.2.0  arch==7.2.0  numpy==2.4.6  scipy==1.17.1  pandas==2.3.3
    python3.11 -m venv /tmp/rl && /tmp/rl/bin/pip install rliable==1.2.0 "pandas<3"
    /tmp/rl/bin/python scripts/rliable_fixtures.py > tests/fixtures/rliable.json

(arch 7.2.0 does not import with pandas 3, hence "pandas<3".)

Seeding: rliable's StratifiedBootstrap.update_indices calls the *global* np.random.choice, so
the `random_state` argument of get_interval_estimates never reaches the index draws. Each
get_interval_estimates / create_performance_profile call below is therefore preceded by
np.random.seed(SEED); within one call the global MT19937 stream runs on across the dict's
keys in insertion order. random_state=RandomState(SEED) is still passed, as a user would.
tests/fixtures/RLIABLE-RECIPE.md describes the draw order and the formulas.
"""
import json
import re
import sys
import warnings

import numpy as np
from rliable import library as rly
from rliable import metrics

SEED, REPS, SIZE = 42, 2000, 0.95
TAU = np.linspace(0.0, 1.5, 16)
METRICS = ["iqm", "median", "mean", "optimality_gap"]
warnings.simplefilter("ignore")  # arch's FutureWarning about random_state


def aggregates(x):
    # The aggregate function from rliable's README, in METRICS order.
    return np.array([metrics.aggregate_iqm(x), metrics.aggregate_median(x),
                     metrics.aggregate_mean(x), metrics.aggregate_optimality_gap(x)])


def cases():
    rs = np.random.RandomState(0)
    basic = {k: np.clip(rs.normal(mu, sd, (5, 4)), 0.0, 1.5)
             for k, mu, sd in (("A", 0.8, 0.3), ("B", 0.6, 0.3), ("C", 0.5, 0.4))}
    rs = np.random.RandomState(1)
    ties = {k: rs.randint(0, 7, (5, 4)) * 0.25 for k in ("A", "B", "C")}
    ties["C"][:, 0] = ties["A"][:, 0]  # an identical task column (PoI's 0.5 shortcut)
    rs = np.random.RandomState(2)
    single = {k: np.clip(rs.normal(mu, 0.3, (10, 1)), 0.0, 1.5)
              for k, mu in (("A", 0.9), ("B", 0.7), ("C", 0.6))}
    rs = np.random.RandomState(3)
    uneven = {k: np.clip(rs.normal(mu, 0.3, (n, 3)), 0.0, 1.5)
              for k, mu, n in (("A", 0.8, 6), ("B", 0.6, 4), ("C", 0.7, 3))}
    return {"basic": basic, "ties": ties, "single_task": single, "uneven_runs": uneven}


def interval(score_dict, func):
    np.random.seed(SEED)
    return rly.get_interval_estimates(score_dict, func, reps=REPS, confidence_interval_size=SIZE,
                                      method="percentile",
                                      random_state=np.random.RandomState(SEED))


def ci_dict(ci):
    return {"lower": ci[0].tolist(), "upper": ci[1].tolist()}


def record_case(scores):
    out = {"methods": list(scores), "scores": {k: v.tolist() for k, v in scores.items()}}
    pt, ci = interval(scores, aggregates)
    out["aggregates"] = {"point": {k: v.tolist() for k, v in pt.items()},
                         "ci": {k: ci_dict(v) for k, v in ci.items()}}
    np.random.seed(SEED)
    prof, prof_ci = rly.create_performance_profile(scores, TAU, reps=REPS,
                                                   confidence_interval_size=SIZE)
    out["performance_profile"] = {"point": {k: v.tolist() for k, v in prof.items()},
                                  "ci": {k: ci_dict(v) for k, v in prof_ci.items()}}
    pairs = {f"A_{k}": [scores["A"], scores[k]] for k in scores if k != "A"}
    pt, ci = interval(pairs, metrics.probability_of_improvement)
    out["probability_of_improvement"] = {
        "pairs": list(pairs), "point": {k: float(v) for k, v in pt.items()},
        "ci": {k: [float(v[0, 0]), float(v[1, 0])] for k, v in ci.items()}}
    return out


def record_index_stream(scores, reps=3):
    """The first bootstrap index arrays rliable actually draws (update_indices hooked)."""
    seen = {"stratified": [], "independent": []}
    orig_s = rly.StratifiedBootstrap.update_indices
    orig_i = rly.StratifiedIndependentBootstrap.update_indices

    def hook_s(self):
        idx = orig_s(self)
        seen["stratified"].append(idx[0].tolist())
        return idx

    def hook_i(self):
        pos, kw = orig_i(self)
        seen["independent"].append([p[0].tolist() for p in pos])
        return pos, kw

    rly.StratifiedBootstrap.update_indices = hook_s
    rly.StratifiedIndependentBootstrap.update_indices = hook_i
    try:
        np.random.seed(SEED)
        rly.get_interval_estimates({"A": scores["A"], "B": scores["B"]}, aggregates, reps=reps)
        np.random.seed(SEED)
        rly.get_interval_estimates({"A_B": [scores["A"], scores["B"]]},
                                   metrics.probability_of_improvement, reps=reps)
    finally:
        rly.StratifiedBootstrap.update_indices = orig_s
        rly.StratifiedIndependentBootstrap.update_indices = orig_i
    a = np.array(scores["A"])
    first = np.array(seen["stratified"][0])
    resampled = a[first, np.arange(a.shape[1])[None, :]]
    return {
        "seed": SEED, "reps_per_method": reps,
        "stratified_A_then_B": seen["stratified"],  # reps for A, then reps for B
        "independent_A_B": seen["independent"],     # per rep: [A indices, B indices]
        "first_resample_A": resampled.tolist(),
        "first_resample_A_aggregates": aggregates(resampled).tolist(),
    }


def main():
    cs = cases()
    rs = np.random.RandomState(SEED)
    raw = rs.randint(0, 2**32, size=10, dtype=np.uint64).tolist()
    out = {
        "meta": {
            "versions": {"rliable": "1.2.0", "arch": "7.2.0", "numpy": np.__version__,
                         "scipy": __import__("scipy").__version__},
            "seed": SEED, "reps": REPS, "confidence_interval_size": SIZE,
            "method": "percentile", "metrics": METRICS, "tau": TAU.tolist(),
            "seeding": "np.random.seed(seed) before every get_interval_estimates / "
                       "create_performance_profile call; stream shared across dict keys "
                       "in insertion order ('methods' / 'pairs')",
            "ci_layout": "lower/upper lists; probability_of_improvement ci is [lower, upper]",
        },
        "mt19937_seed42_first_u32": raw,
        "randint_seed42_0_5_size10": np.random.RandomState(SEED).randint(0, 5, size=10).tolist(),
        "index_stream": record_index_stream(cs["basic"]),
        "cases": {name: record_case(s) for name, s in cs.items()},
    }
    text = json.dumps(out, indent=1)
    # Put each innermost list of numbers on one line.
    text = re.sub(r"\[\s+([-+0-9.eE,\s]+?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]",
                  text)
    sys.stdout.write(text + "\n")


if __name__ == "__main__":
    main()
