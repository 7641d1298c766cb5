#!/usr/bin/env python3
"""The IMM's trade-off on the kick: its defaults against a grid of settings.

    python3 tools/imm_tradeoff.py grid [--estlab BIN] [--runs 100] [--append]
        [--q-low 1] [--q-high 100,200,400,800] [--p01 0.001,…] [--p10 0.05,0.1,0.2]
        [--csv data/imm-tradeoff.csv] [--png reports/figures/imm_tradeoff.png]
    python3 tools/imm_tradeoff.py score RUNS.parquet [--scenario kick]
        [--baseline ekf-analytic] [--estimator imm] [--kick 2.2]
    python3 tools/imm_tradeoff.py plot [--csv …] [--png …]

`grid` writes, for every (q_low, q_high, p01, p10) of the grid, a temporary
experiment: the kick scenario of experiments/kick.yaml (seed, plant, noise and
controller its defaults, `runs` runs), the estimators `ekf-analytic` and an
`imm` with modes q_scale q_low and q_high (of the entry's Q, itself 4·Q_true)
and the transition [[1 − p01, p01], [p10, 1 − p10]]; runs it with
`--record none`, scores its runs.parquet, and writes one row per setting to the
CSV (with --append, beside the settings already there), then the figure.
data/imm-tradeoff.csv is these four, about two minutes on two cores:

    grid                                    # q_low 1: the grid of issue #29
    grid --append --q-high 25,50,100 --p01 0.0001,0.0002,0.0005,0.001 --p10 0.2,0.3,0.5
    grid --append --q-low 0.25,0.5 --q-high 100,200,400 --p01 0.001,0.002,0.005 --p10 0.1,0.2
    grid --append --q-low 0.25,0.35,0.5 --q-high 75,100,150 --p01 0.0015,0.002,0.003 \
         --p10 0.1,0.15,0.2

No setting with q_low = 1 meets (a) and (b) together: the manoeuvre mode's
share of the mixture adds to the quiet mode's spread before the kick. A quiet
mode at half the entry's Q makes up for it.
`score` scores an existing runs.parquet (e.g. data/imm/runs.parquet) and prints
the three requirements of issue #29.

The scores, from runs.parquet alone, per run r (the runs both estimators
completed), with the kick at step d (t = 6 s) and the window after it the
first second, steps [d, d + 1 s):
- RMSE ω over [d, d + 1 s) ("after") and over [0, d) ("before");
- the mean NEES over [d, d + 1 s) (its mean over runs is the ANEES of that
  window).
Each is a ratio of means over runs, imm against the baseline, R = ā / b̄, with
a paired 95 % t-interval by the delta method: z_r = a_r − R·b_r,
R ± t_{0.975, n−1} · sd(z) / (√n · b̄).

The requirements (the defaults must meet them): (a) RMSE ω after at least 8 %
below the EKF's with the whole CI (upper bound ≤ 0.92); (b) RMSE ω before at
most 2 % above (ratio ≤ 1.02); (c) ANEES after at most 0.6× the EKF's.

The floor: no filter can know of the kick before the first reading after it.
With readings every `k` steps from the kick's step on (the reading at the
kick's own step sees θ before the kick has moved it), every filter carries the
whole kick Δω (2.2 rad/s; `score --kick`) as
ω error for those k steps: an RMS of Δω·√(k/50) over the 50 steps of the first
second (0.70 rad/s at 10 Hz). Its ratio to the
EKF's RMSE ω after is drawn as a line.

Needs polars, numpy, scipy, matplotlib (pip install polars numpy scipy
matplotlib); no test uses it.
"""
import argparse
import csv
import itertools
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import polars as pl
from scipy import stats

ROOT = Path(__file__).resolve().parent.parent
KICK_T, KICK = 6.0, 2.2
P01 = [0.001, 0.002, 0.005, 0.01, 0.02]
P10 = [0.05, 0.1, 0.2]
Q_HIGH = [100, 200, 400, 800]
# The defaults of crates/estimators/src/imm.rs (DEFAULT_Q_SCALES, DEFAULT_TRANSITION).
DEFAULT = (0.5, 100.0, 0.0015, 0.1)
FIELDS = [
    "q_low", "q_high", "p01", "p10", "runs",
    "rmse_after_imm", "rmse_after_ekf", "after_ratio", "after_lo", "after_hi",
    "rmse_before_imm", "rmse_before_ekf", "before_ratio", "before_lo", "before_hi",
    "anees_after_imm", "anees_after_ekf", "anees_ratio", "anees_lo", "anees_hi",
    "floor_ratio", "meets_a", "meets_b", "meets_c", "default",
]


def ratio(a, b):
    """Ratio of means ā/b̄ of paired samples with a delta-method 95 % t-interval."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = len(a)
    r = a.mean() / b.mean()
    if n < 2:
        return r, math.nan, math.nan
    z = a - r * b
    h = stats.t.ppf(0.975, n - 1) * z.std(ddof=1) / (math.sqrt(n) * b.mean())
    return r, r - h, r + h


def per_run(path, scenario):
    """Per (estimator, run): RMSE ω after and before the kick, mean NEES after,
    and whether the run completed; plus the kick step and the blind steps."""
    df = pl.read_parquet(
        path, columns=["scenario", "estimator", "run", "step", "t", "z",
                       "omega_true", "omega_hat", "nees", "status"]
    ).filter(pl.col("scenario") == scenario)
    t = df.filter(pl.col("step") == 1)["t"][0]
    dt = t - df.filter(pl.col("step") == 0)["t"][0]
    d = round(KICK_T / dt)
    post_end = d + round(1.0 / dt)
    # Readings of one run: the first step after d with a reading.
    one = df.filter((pl.col("run") == df["run"][0]) & (pl.col("estimator") == df["estimator"][0]))
    after = one.filter((pl.col("step") > d) & pl.col("z").is_not_null())["step"]
    blind = (after[0] - d) if len(after) else post_end - d
    e2 = (pl.col("omega_hat") - pl.col("omega_true")) ** 2
    g = df.group_by(["estimator", "run"]).agg(
        (pl.col("status") == "diverged").any().alias("diverged"),
        e2.filter(pl.col("step") >= d, pl.col("step") < post_end).mean().sqrt().alias("after"),
        e2.filter(pl.col("step") < d).mean().sqrt().alias("before"),
        pl.col("nees").filter(pl.col("step") >= d, pl.col("step") < post_end).mean().alias("nees"),
    )
    return g, d, post_end - d, blind


def score(path, scenario="kick", baseline="ekf-analytic", estimator="imm", kick=KICK):
    g, d, window, blind = per_run(path, scenario)
    a = g.filter(pl.col("estimator") == estimator).rename(
        {"after": "a_after", "before": "a_before", "nees": "a_nees", "diverged": "a_div"})
    b = g.filter(pl.col("estimator") == baseline).rename(
        {"after": "b_after", "before": "b_before", "nees": "b_nees", "diverged": "b_div"})
    j = a.join(b, on="run").filter(~pl.col("a_div") & ~pl.col("b_div")).sort("run")
    if j.height == 0:
        raise SystemExit(f"{path}: no run that both {estimator} and {baseline} completed")
    after = ratio(j["a_after"], j["b_after"])
    before = ratio(j["a_before"], j["b_before"])
    anees = ratio(j["a_nees"], j["b_nees"])
    floor = kick * math.sqrt(blind / window)
    return {
        "runs": j.height,
        "rmse_after_imm": j["a_after"].mean(), "rmse_after_ekf": j["b_after"].mean(),
        "after_ratio": after[0], "after_lo": after[1], "after_hi": after[2],
        "rmse_before_imm": j["a_before"].mean(), "rmse_before_ekf": j["b_before"].mean(),
        "before_ratio": before[0], "before_lo": before[1], "before_hi": before[2],
        "anees_after_imm": j["a_nees"].mean(), "anees_after_ekf": j["b_nees"].mean(),
        "anees_ratio": anees[0], "anees_lo": anees[1], "anees_hi": anees[2],
        "floor_ratio": floor / j["b_after"].mean(),
        "meets_a": bool(after[2] <= 0.92), "meets_b": bool(before[0] <= 1.02),
        "meets_c": bool(anees[0] <= 0.6),
    }


def experiment(q_low, q_high, p01, p10, runs):
    return f"""description: imm trade-off on the kick (tools/imm_tradeoff.py), q {q_low} and {q_high}, p01 {p01}, p10 {p10}.
runs: {runs}
estimators:
  - ekf-analytic
  - name: imm
    label: imm
    modes: [{{ q_scale: {q_low} }}, {{ q_scale: {q_high} }}]
    transition: [[{1 - p01!r}, {p01!r}], [{p10!r}, {1 - p10!r}]]
baseline: ekf-analytic
scenarios:
  - name: kick
    events:
      - kick: {{ t: {KICK_T}, delta_omega: {KICK} }}
"""


def fmt(v):
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def grid(args):
    rows = []
    with tempfile.TemporaryDirectory(prefix="imm-tradeoff-") as tmp:
        for q_low, q_high, p01, p10 in itertools.product(args.q_low, args.q_high, args.p01,
                                                          args.p10):
            name = f"imm_l{q_low}_q{q_high}_a{p01}_b{p10}".replace(".", "p")
            yaml = Path(tmp) / f"{name}.yaml"
            yaml.write_text(experiment(q_low, q_high, p01, p10, args.runs))
            out = Path(tmp) / name
            subprocess.run(
                [args.estlab, "experiment", str(yaml), "--record", "none",
                 "--out", str(out), "--quiet"],
                check=True, cwd=ROOT, stdout=subprocess.DEVNULL,
            )
            s = score(out / "data" / name / "runs.parquet")
            s.update(q_low=q_low, q_high=q_high, p01=p01, p10=p10,
                     default=(q_low, q_high, p01, p10) == DEFAULT)
            rows.append(s)
            print(f"q {q_low:g}/{q_high:<4g} p01 {p01:<6} p10 {p10:<5} after {s['after_ratio']:.3f} "
                  f"[{s['after_lo']:.3f}, {s['after_hi']:.3f}]  before {s['before_ratio']:.3f} "
                  f"[{s['before_lo']:.3f}, {s['before_hi']:.3f}]  ANEES {s['anees_ratio']:.3f} "
                  f"[{s['anees_lo']:.3f}, {s['anees_hi']:.3f}]  "
                  f"{'meets' if s['meets_a'] and s['meets_b'] and s['meets_c'] else ''}",
                  flush=True)
    key = lambda r: tuple(float(r[k]) for k in ("q_low", "q_high", "p01", "p10"))
    table = {}
    if args.append and Path(args.csv).exists():
        with open(args.csv) as f:
            table = {key(r): r for r in csv.DictReader(f)}
    for r in rows:
        table[key(r)] = {k: fmt(r[k]) for k in FIELDS}
    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(FIELDS)
        for k in sorted(table, key=lambda k: (-k[0], k[1], k[2], k[3])):
            w.writerow([table[k][f] for f in FIELDS])
    print(f"wrote {args.csv}")
    plot(args)


def plot(args):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.lines import Line2D

    with open(args.csv) as f:
        rows = list(csv.DictReader(f))
    num = lambda r, k: float(r[k])
    meets = lambda r: r["meets_a"] == r["meets_b"] == r["meets_c"] == "yes"
    x_max = 1.35
    fig, ax = plt.subplots(figsize=(9, 6.4), dpi=130)
    markers = {1.0: "o", 0.5: "s", 0.35: "D", 0.25: "^"}
    q_highs = sorted({num(r, "q_high") for r in rows})
    norm = LogNorm(min(q_highs), max(q_highs))
    shown = [r for r in rows if num(r, "before_ratio") <= x_max]
    for q_low in sorted({num(r, "q_low") for r in rows}, reverse=True):
        sel = [r for r in shown if num(r, "q_low") == q_low]
        sc = ax.scatter(
            [num(r, "before_ratio") for r in sel], [num(r, "after_ratio") for r in sel],
            c=[num(r, "q_high") for r in sel], cmap="viridis", norm=norm,
            marker=markers.get(q_low, "P"), s=34,
            edgecolors="black", linewidths=[1.3 if meets(r) else 0.0 for r in sel],
            alpha=0.85, zorder=3,
        )
    fig.colorbar(sc, ax=ax, pad=0.01).set_label("manoeuvre mode q_scale (q_high)")
    ax.scatter([1.0], [1.0], marker="X", s=80, color="0.2", zorder=4)
    ax.annotate("ekf-analytic (1, 1)", (1.0, 1.0), xytext=(1.05, 0.985), fontsize=8,
                color="0.2", arrowprops=dict(arrowstyle="-", color="0.3", lw=0.7))
    for r in (r for r in rows if r["default"] == "yes"):
        x, y = num(r, "before_ratio"), num(r, "after_ratio")
        ax.errorbar(x, y, xerr=[[x - num(r, "before_lo")], [num(r, "before_hi") - x]],
                    yerr=[[y - num(r, "after_lo")], [num(r, "after_hi") - y]],
                    fmt="none", ecolor="crimson", elinewidth=1.2, capsize=3, zorder=5)
        ax.scatter([x], [y], marker="*", s=380, facecolors="none", edgecolors="crimson",
                   linewidths=1.5, zorder=6)
        ax.annotate(
            f"default: q_scale {num(r, 'q_low'):g} and {num(r, 'q_high'):g}, "
            f"p01 {num(r, 'p01'):g}, p10 {num(r, 'p10'):g}\n"
            f"after {y:.3f} [{num(r, 'after_lo'):.3f}, {num(r, 'after_hi'):.3f}], "
            f"before {x:.3f} [{num(r, 'before_lo'):.3f}, {num(r, 'before_hi'):.3f}],\n"
            f"ANEES after {num(r, 'anees_ratio'):.3f}× [{num(r, 'anees_lo'):.3f}, "
            f"{num(r, 'anees_hi'):.3f}]",
            (x, y), xytext=(1.165, 0.70), color="crimson", fontsize=8,
            arrowprops=dict(arrowstyle="-", color="crimson", lw=0.8), zorder=6,
        )
    floor = float(np.mean([num(r, "floor_ratio") for r in rows]))
    ax.set_xlim(min(num(r, "before_ratio") for r in rows) - 0.01, x_max)
    ax.set_ylim(floor - 0.03, 1.01)
    ax.axhline(floor, color="0.35", ls="--", lw=1)
    ax.text(ax.get_xlim()[1], floor - 0.004, f"floor {floor:.3f}: every filter is blind to "
            "the kick until the next reading (2.2 rad/s for 0.1 s, 0.70 rad/s RMS) ",
            ha="right", va="top", fontsize=8, color="0.3")
    ax.axhline(0.92, color="tab:red", ls=":", lw=1)
    ax.axvline(1.02, color="tab:red", ls=":", lw=1)
    ax.text(1.022, 1.005, "(b) before ≤ 1.02", va="top", fontsize=8, color="tab:red")
    ax.text(ax.get_xlim()[1], 0.922, "(a) after ≤ 0.92 (whole CI) ", ha="right", va="bottom",
            fontsize=8, color="tab:red")
    off = len(rows) - len(shown)
    if off:
        ax.text(ax.get_xlim()[1], 0.785, f"{off} settings with before > {x_max} (up to "
                f"{max(num(r, 'before_ratio') for r in rows):.2f}) off the right edge → ",
                ha="right", fontsize=8, color="0.4")
    ax.set_xlabel("RMSE ω before the kick, t ∈ [0, 6) s, ratio to ekf-analytic's")
    ax.set_ylabel("RMSE ω in the first second after it, t ∈ [6, 7) s, ratio to ekf-analytic's")
    ax.set_title(f"imm on the kick ({rows[0]['runs']} paired runs): one point per setting "
                 "(q_low, q_high, p01, p10)\nblack edge: meets (a) after, (b) before and "
                 "(c) ANEES after ≤ 0.6×", fontsize=9)
    handles = [Line2D([], [], ls="", marker=markers.get(q, "P"), color="0.45",
                      label=f"q_low = {q:g}") for q in sorted({num(r, "q_low") for r in rows},
                                                          reverse=True)]
    ax.legend(handles=handles, loc="upper right", fontsize=8, title="quiet mode q_scale",
              title_fontsize=8)
    ax.grid(alpha=0.3)
    # A zoom on the corner the requirements leave, settings that meet all three edged.
    ins = ax.inset_axes([0.08, 0.2, 0.34, 0.34])
    box = (0.995, 1.035, 0.87, 0.93)
    near = [r for r in rows if box[0] <= num(r, "before_ratio") <= box[1]
            and box[2] <= num(r, "after_ratio") <= box[3]]
    for r in near:
        ins.scatter([num(r, "before_ratio")], [num(r, "after_ratio")], c=[num(r, "q_high")],
                    cmap="viridis", norm=norm, marker=markers.get(num(r, "q_low"), "P"), s=30,
                    edgecolors="black", linewidths=1.3 if meets(r) else 0.0, zorder=3)
        if r["default"] == "yes":
            ins.errorbar(num(r, "before_ratio"), num(r, "after_ratio"),
                         xerr=[[num(r, "before_ratio") - num(r, "before_lo")],
                               [num(r, "before_hi") - num(r, "before_ratio")]],
                         yerr=[[num(r, "after_ratio") - num(r, "after_lo")],
                               [num(r, "after_hi") - num(r, "after_ratio")]],
                         fmt="none", ecolor="crimson", elinewidth=1.1, capsize=2, zorder=4)
            ins.scatter([num(r, "before_ratio")], [num(r, "after_ratio")], marker="*", s=260,
                        facecolors="none", edgecolors="crimson", linewidths=1.3, zorder=5)
    ins.axhline(0.92, color="tab:red", ls=":", lw=1)
    ins.axvline(1.02, color="tab:red", ls=":", lw=1)
    ins.set_xlim(box[0], box[1])
    ins.set_ylim(box[2], box[3])
    ins.tick_params(labelsize=7)
    ins.set_title("zoom (default: ★ with its 95 % CIs)", fontsize=7.5)
    ins.grid(alpha=0.3)
    ax.indicate_inset_zoom(ins, edgecolor="0.5")
    fig.tight_layout()
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png)
    print(f"wrote {args.png}")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    target = os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))
    g = sub.add_parser("grid")
    g.add_argument("--estlab", default=str(Path(target) / "release" / "estlab"))
    g.add_argument("--runs", type=int, default=100)
    g.add_argument("--append", action="store_true",
                   help="keep the CSV's other settings (a setting run again is replaced)")
    floats = lambda v: [float(x) for x in v.split(",")]
    g.add_argument("--q-low", type=floats, default=[1.0], help="quiet mode q_scale, e.g. 1")
    g.add_argument("--q-high", type=floats, default=[float(q) for q in Q_HIGH],
                   help="manoeuvre mode q_scale, e.g. 100,200,400,800")
    g.add_argument("--p01", type=floats, default=P01, help="P(quiet → manoeuvre), e.g. 0.001,0.002")
    g.add_argument("--p10", type=floats, default=P10, help="P(manoeuvre → quiet), e.g. 0.05,0.1")
    for q in (g, sub.add_parser("plot")):
        q.add_argument("--csv", default=str(ROOT / "data" / "imm-tradeoff.csv"))
        q.add_argument("--png", default=str(ROOT / "reports" / "figures" / "imm_tradeoff.png"))
    s = sub.add_parser("score")
    s.add_argument("runs_parquet")
    s.add_argument("--scenario", default="kick")
    s.add_argument("--baseline", default="ekf-analytic")
    s.add_argument("--estimator", default="imm")
    s.add_argument("--kick", type=float, default=KICK, help="the kick's Δω (rad/s), for the floor")
    args = p.parse_args()
    if args.cmd == "grid":
        grid(args)
    elif args.cmd == "plot":
        plot(args)
    else:
        r = score(args.runs_parquet, args.scenario, args.baseline, args.estimator, args.kick)
        print(f"{args.estimator} against {args.baseline}, scenario {args.scenario}, "
              f"{r['runs']} paired runs (ratio of means, 95 % CI):")
        print(f"  (a) RMSE ω [6, 7) s: {r['rmse_after_imm']:.4f} vs {r['rmse_after_ekf']:.4f} rad/s, "
              f"ratio {r['after_ratio']:.4f} [{r['after_lo']:.4f}, {r['after_hi']:.4f}] "
              f"{'meets' if r['meets_a'] else 'FAILS'} (CI ≤ 0.92)")
        print(f"  (b) RMSE ω [0, 6) s: {r['rmse_before_imm']:.4f} vs {r['rmse_before_ekf']:.4f} rad/s, "
              f"ratio {r['before_ratio']:.4f} [{r['before_lo']:.4f}, {r['before_hi']:.4f}] "
              f"{'meets' if r['meets_b'] else 'FAILS'} (≤ 1.02)")
        print(f"  (c) ANEES [6, 7) s: {r['anees_after_imm']:.3f} vs {r['anees_after_ekf']:.3f}, "
              f"ratio {r['anees_ratio']:.4f} [{r['anees_lo']:.4f}, {r['anees_hi']:.4f}] "
              f"{'meets' if r['meets_c'] else 'FAILS'} (≤ 0.6)")
        print(f"  floor (blind until the next reading): {r['floor_ratio']:.3f} of the EKF's RMSE ω after")
        sys.exit(0 if r["meets_a"] and r["meets_b"] and r["meets_c"] else 1)


if __name__ == "__main__":
    main()
