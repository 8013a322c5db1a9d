#!/usr/bin/env python3
"""Re-derives tests/fixtures/rliable.json from tests/fixtures/RLIABLE-RECIPE.md, stdlib only.

    python3 scripts/rliable_recipe_check.py tests/fixtures/rliable.json

A pure-Python MT19937, numpy's legacy masked-rejection randint and numpy's summation and
percentile rules; no numpy, no rliable. Everything must match bit for bit except IQM, whose
sum order follows np.partition (CPU-dependent SIMD select), so IQM is checked to 1e-14.
"""
import json
import sys


class MT19937:
    def __init__(self, seed):  # init_genrand, as RandomState(seed) / np.random.seed(seed)
        self.mt = [seed & 0xFFFFFFFF]
        for i in range(1, 624):
            p = self.mt[-1]
            self.mt.append((1812433253 * (p ^ (p >> 30)) + i) & 0xFFFFFFFF)
        self.i = 624

    def next_u32(self):
        if self.i == 624:
            mt = self.mt
            for k in range(624):
                y = (mt[k] & 0x80000000) | (mt[(k + 1) % 624] & 0x7FFFFFFF)
                mt[k] = mt[(k + 397) % 624] ^ (y >> 1) ^ (0x9908B0DF if y & 1 else 0)
            self.i = 0
        y = self.mt[self.i]
        self.i += 1
        y ^= y >> 11
        y ^= (y << 7) & 0x9D2C5680
        y ^= (y << 15) & 0xEFC60000
        return y ^ (y >> 18)

    def below(self, n):  # one element of legacy randint(0, n) / choice(n): mask + reject
        rng = n - 1
        if rng == 0:
            return 0  # consumes no draw
        mask = rng
        for s in (1, 2, 4, 8, 16):
            mask |= mask >> s
        while True:
            v = self.next_u32() & mask
            if v <= rng:
                return v


def pairwise_sum(a):  # numpy's float64 add.reduce over a contiguous 1-D run
    n = len(a)
    if n < 8:
        s = a[0] if n else 0.0
        for v in a[1:]:
            s += v
        return s
    if n <= 128:
        r = list(a[:8])
        i = 8
        while i < n - n % 8:
            for j in range(8):
                r[j] += a[i + j]
            i += 8
        s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for v in a[i:]:
            s += v
        return s
    h = n // 2
    h -= h % 8
    return pairwise_sum(a[:h]) + pairwise_sum(a[h:])


def mean1d(a):
    return pairwise_sum(a) / len(a)


def task_means(x):  # np.mean(x, axis=0) of a C-contiguous runs x tasks matrix
    R, T = len(x), len(x[0])
    if T == 1:
        return [pairwise_sum([row[0] for row in x]) / R]
    acc = list(x[0])
    for row in x[1:]:
        acc = [a + v for a, v in zip(acc, row)]
    return [a / R for a in acc]


def flat(x):
    return [v for row in x for v in row]


def iqm(x):  # scipy.stats.trim_mean(x, 0.25, axis=None), summed in sorted order
    s = sorted(flat(x))
    lo = int(0.25 * len(s))
    return mean1d(s[lo:len(s) - lo])


def median(x):
    m = sorted(task_means(x))
    h = len(m) // 2
    return m[h] if len(m) % 2 else (m[h - 1] + m[h]) / 2.0


def mean(x):
    return mean1d(task_means(x))


def optimality_gap(x, gamma=1.0):
    return gamma - mean1d([min(v, gamma) for v in flat(x)])


def aggregates(x):
    return [iqm(x), median(x), mean(x), optimality_gap(x)]


def poi(x, y):
    probs = []
    for t in range(len(x[0])):
        xs, ys = [r[t] for r in x], [r[t] for r in y]
        if xs == ys:
            probs.append(0.5)
            continue
        u = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in xs for b in ys)
        probs.append(u / (len(xs) * len(ys)))  # = Mann-Whitney U1 / (nx*ny), exact
    return mean1d(probs)


def profile(x, taus):
    v = flat(x)
    return [sum(1 for s in v if s > tau) / len(v) for tau in taus]


def resample(g, x):  # one StratifiedBootstrap.update_indices + _resample
    R, T = len(x), len(x[0])
    idx = [[g.below(R) for _ in range(T)] for _ in range(R)]  # C order: row by row
    return [[x[idx[r][t]][t] for t in range(T)] for r in range(R)], idx


def percentile(values, q):  # np.percentile(values, q), method='linear'
    s = sorted(values)
    n = len(s)
    vi = (n - 1) * (q / 100.0)
    if vi >= n - 1:
        return s[-1]
    lo = int(vi)  # floor, vi >= 0
    g = vi - lo
    a, b = s[lo], s[lo + 1]
    d = b - a
    return b - d * (1.0 - g) if g >= 0.5 else a + d * g


def conf_int(stats, size):  # arch conf_int(method='percentile'), stats: reps x k
    alpha = (1.0 - size) / 2
    qs = (100 * alpha, 100 * (1.0 - alpha))
    cols = list(zip(*stats))
    return ([percentile(c, qs[0]) for c in cols], [percentile(c, qs[1]) for c in cols])


def bootstrap(score_dict, func, reps, seed, size):  # get_interval_estimates, shared stream
    g = MT19937(seed)
    out = {}
    for key, data in score_dict.items():
        stats = []
        for _ in range(reps):
            if isinstance(data, tuple):  # StratifiedIndependentBootstrap: each arg in order
                stats.append([func(*[resample(g, d)[0] for d in data])])
            else:
                stats.append(func(resample(g, data)[0]))
        out[key] = conf_int(stats, size)
    return out


def check(name, got, want, tol=0.0):
    bad = [(i, g, w) for i, (g, w) in enumerate(zip(got, want)) if abs(g - w) > tol]
    if bad or len(got) != len(want):
        sys.exit(f"MISMATCH {name}: {bad[:3]}")


def main(path):
    fx = json.load(open(path))
    meta = fx["meta"]
    seed, reps, size, taus = meta["seed"], meta["reps"], meta["confidence_interval_size"], meta["tau"]
    g = MT19937(seed)
    check("raw u32", [g.next_u32() for _ in range(10)], fx["mt19937_seed42_first_u32"])
    g = MT19937(seed)
    check("randint", [g.below(5) for _ in range(10)], fx["randint_seed42_0_5_size10"])
    st = fx["index_stream"]
    sc = fx["cases"]["basic"]["scores"]
    g = MT19937(seed)
    for k, want in enumerate(st["stratified_A_then_B"]):
        x = sc["A"] if k < st["reps_per_method"] else sc["B"]
        check(f"index rep {k}", flat(resample(g, x)[1]), flat(want))
    g = MT19937(seed)
    for k, want in enumerate(st["independent_A_B"]):
        check(f"indep rep {k}", flat(resample(g, sc["A"])[1]) + flat(resample(g, sc["B"])[1]),
              flat(want[0]) + flat(want[1]))
    for name, case in fx["cases"].items():
        scores = case["scores"]
        agg, pp, pi = case["aggregates"], case["performance_profile"], case["probability_of_improvement"]
        ci = bootstrap(scores, aggregates, reps, seed, size)
        for k, x in scores.items():
            p = aggregates(x)
            check(f"{name} {k} iqm", p[:1], agg["point"][k][:1], 1e-14)
            check(f"{name} {k} point", p[1:], agg["point"][k][1:])
            lo, hi = ci[k]
            check(f"{name} {k} iqm ci", [lo[0], hi[0]],
                  [agg["ci"][k]["lower"][0], agg["ci"][k]["upper"][0]], 1e-14)
            check(f"{name} {k} ci lo", lo[1:], agg["ci"][k]["lower"][1:])
            check(f"{name} {k} ci hi", hi[1:], agg["ci"][k]["upper"][1:])
        pci = bootstrap(scores, lambda x: profile(x, taus), reps, seed, size)
        for k, x in scores.items():
            check(f"{name} {k} profile", profile(x, taus), pp["point"][k])
            check(f"{name} {k} profile lo", pci[k][0], pp["ci"][k]["lower"])
            check(f"{name} {k} profile hi", pci[k][1], pp["ci"][k]["upper"])
        pairs = {p: (scores["A"], scores[p[2:]]) for p in pi["pairs"]}
        poci = bootstrap(pairs, poi, reps, seed, size)
        for p, (x, y) in pairs.items():
            check(f"{name} {p} poi", [poi(x, y)], [pi["point"][p]])
            check(f"{name} {p} poi ci", [poci[p][0][0], poci[p][1][0]], pi["ci"][p])
        print(f"{name}: ok")
    print("all fixtures reproduced")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tests/fixtures/rliable.json")
