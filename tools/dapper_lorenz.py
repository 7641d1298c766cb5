#!/usr/bin/env python3
"""DAPPER 1.7.1 on the Lorenz-63 and Lorenz-96 settings of experiments/lorenz63.yaml
and experiments/lorenz96.yaml, for reports/bench/README.md: each method's analysis
RMSE (`rmse.a`, after DAPPER's burn-in) and wall time per observation cycle, one
1,000-cycle run per seed.

    python3 -m venv /tmp/dapper && /tmp/dapper/bin/pip install dapper==1.7.1
    /tmp/dapper/bin/python tools/dapper_lorenz.py [SEEDS] [--only lorenz63|lorenz96] [--method LABEL]

Besides the mean, each row gives the median with its distribution-free 95 %
interval (ranks from Binomial(n, 1/2), as estlab's summary.md) and the runs above
twice the published value (a filter that lost the trajectory).

No test needs it. The wall time is `assimilate` alone (the truth and readings are
simulated before the clock starts), as estlab's `benches/lorenz.rs` times its filters.
"""

import math
import statistics
import sys
import time

import dapper as dpr
import dapper.da_methods as da

MODELS = {
    "lorenz63": (
        "dapper.mods.Lorenz63.sakov2012",
        [
            ("ekf", 0.92, lambda: da.ExtKF(infl=180)),
            ("sqrt-enkf N=10", 0.60, lambda: da.EnKF("Sqrt", N=10, infl=1.02, rot=True)),
            ("enkf N=100", 0.56, lambda: da.EnKF("PertObs", N=100, infl=1.01)),
            ("pf N=800", 0.28, lambda: da.PartFilt(N=800, reg=0.9, NER=0.2)),
        ],
    ),
    "lorenz96": (
        "dapper.mods.Lorenz96.sakov2008",
        [
            ("ekf", 0.24, lambda: da.ExtKF(infl=10)),
            ("enkf N=40", 0.22, lambda: da.EnKF("PertObs", N=40, infl=1.06)),
            ("sqrt-enkf N=24", 0.18, lambda: da.EnKF("Sqrt", N=24, infl=1.013, rot=True)),
            ("letkf N=7", 0.22, lambda: da.LETKF(N=7, rot=True, infl=1.04, loc_rad=4)),
        ],
    ),
}


def median_interval(values):
    """The median and its 95 % interval [x_(j), x_(n+1-j)], j the largest rank
    with P(B <= j - 1) <= 0.025 for B ~ Binomial(n, 1/2) (None below 6 values)."""
    v = sorted(values)
    n = len(v)
    median = statistics.median(v)
    tail, j = 0.0, 0
    while j < n // 2:
        tail += math.comb(n, j) / 2**n
        if tail > 0.025:
            break
        j += 1
    if j == 0:
        return median, None, None
    return median, v[j - 1], v[n - j]


def flag(name):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else None


def main():
    values = {flag("--only"), flag("--method")}
    args = [a for a in sys.argv[1:] if not a.startswith("--") and a not in values]
    seeds = int(args[0]) if args else 10
    only, method = flag("--only"), flag("--method")
    print(f"DAPPER {dpr.__version__}, {seeds} seeds per method (3000 onwards)")
    print("| model | method | published | rmse.a mean ± 95 % CI | median [95 % CI] | min | max | runs above 2× published | s per cycle (median) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, (module, methods) in MODELS.items():
        if only and name != only:
            continue
        hmm = __import__(module, fromlist=["HMM"]).HMM
        cycles = hmm.tseq.Ko
        for label, published, make in methods:
            if method and label != method:
                continue
            rmse, wall = [], []
            for seed in range(seeds):
                dpr.set_seed(3000 + seed)
                xx, yy = hmm.simulate()
                xp = make()
                t0 = time.perf_counter()
                xp.assimilate(hmm, xx, yy)
                wall.append((time.perf_counter() - t0) / cycles)
                xp.stats.average_in_time()
                rmse.append(float(xp.avrgs.err.rms.a.val))
            mean = statistics.mean(rmse)
            half = 1.96 * statistics.stdev(rmse) / math.sqrt(len(rmse)) if len(rmse) > 1 else float("nan")
            med, lo, hi = median_interval(rmse)
            interval = f"[{lo:.3f}, {hi:.3f}]" if lo is not None else "(too few)"
            far = sum(r > 2 * published for r in rmse)
            print(
                f"| {name} | {label} | {published} | {mean:.3f} ± {half:.3f} | {med:.3f} {interval} | {min(rmse):.3f} | {max(rmse):.3f} | {far} | {statistics.median(wall):.3e} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
