#!/usr/bin/env python3
"""DAPPER 1.7.1 on the Lorenz-63 and Lorenz-96 settings of experiments/lorenz63.yaml
and experiments/lorenz96.yaml, for reports/bench/README.md: each method's analysis
RMSE (`rmse.a`, after DAPPER's burn-in) and wall time per observation cycle, one
1,000-cycle run per seed.

    python3 -m venv /tmp/dapper && /tmp/dapper/bin/pip install dapper==1.7.1
    /tmp/dapper/bin/python tools/dapper_lorenz.py [SEEDS] [--only lorenz63|lorenz96]

No test needs it. The wall time is `assimilate` alone (the truth and readings are
simulated before the clock starts), as estlab's `benches/lorenz.rs` times its filters.
"""

import sys
import time
import statistics

import dapper as dpr
import dapper.da_methods as da

MODELS = {
    "lorenz63": (
        "dapper.mods.Lorenz63.sakov2012",
        [
            ("ekf", lambda: da.ExtKF(infl=180)),
            ("sqrt-enkf N=10", lambda: da.EnKF("Sqrt", N=10, infl=1.02, rot=True)),
            ("enkf N=100", lambda: da.EnKF("PertObs", N=100, infl=1.01)),
            ("pf N=800", lambda: da.PartFilt(N=800, reg=0.9, NER=0.2)),
        ],
    ),
    "lorenz96": (
        "dapper.mods.Lorenz96.sakov2008",
        [
            ("ekf", lambda: da.ExtKF(infl=10)),
            ("enkf N=40", lambda: da.EnKF("PertObs", N=40, infl=1.06)),
            ("sqrt-enkf N=24", lambda: da.EnKF("Sqrt", N=24, infl=1.013, rot=True)),
            ("letkf N=7", lambda: da.LETKF(N=7, rot=True, infl=1.04, loc_rad=4)),
        ],
    ),
}


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    seeds = int(args[0]) if args else 10
    only = None
    if "--only" in sys.argv:
        only = sys.argv[sys.argv.index("--only") + 1]
    print(f"DAPPER {dpr.__version__}, {seeds} seeds per method")
    print("| model | method | rmse.a mean | min | max | s per cycle (median) |")
    print("|---|---|---:|---:|---:|---:|")
    for name, (module, methods) in MODELS.items():
        if only and name != only:
            continue
        hmm = __import__(module, fromlist=["HMM"]).HMM
        cycles = hmm.tseq.Ko
        for label, make in methods:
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
            print(
                f"| {name} | {label} | {statistics.mean(rmse):.3f} | {min(rmse):.3f} | {max(rmse):.3f} | {statistics.median(wall):.3e} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
