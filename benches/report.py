#!/usr/bin/env python3
"""Write reports/bench/README.md from criterion's latest estimates and two
measured experiment runs. Run after `cargo bench` (or `just bench`):

    python3 benches/report.py            # or: just bench-report
    python3 benches/report.py --recording   # only what recording costs (no criterion needed)

Reads $CARGO_TARGET_DIR/criterion (default ./target/criterion); runs the release
binary for the wall-time breakdown and the peak-memory comparison.
"""

import glob
import json
import math
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
CRITERION = TARGET / "criterion"
BINARY = TARGET / "release" / "estlab"


def estimates():
    """(group, function, value) -> mean ns per iteration, and throughput elements."""
    out = {}
    for bench in glob.glob(str(CRITERION / "**" / "new" / "benchmark.json"), recursive=True):
        meta = json.load(open(bench))
        est = json.load(open(Path(bench).parent / "estimates.json"))
        key = (meta["group_id"], meta.get("function_id") or "", meta.get("value_str") or "")
        elems = (meta.get("throughput") or {}).get("Elements")
        out[key] = (est["mean"]["point_estimate"], est["mean"]["confidence_interval"], elems)
    return out


def ns(v):
    if v != v:  # NaN: not measured
        return "—"
    return f"{v:.1f} ns" if v < 1000 else f"{v / 1000:.2f} µs" if v < 1e6 else f"{v / 1e6:.2f} ms"


def fit_exponent(points):
    """Least-squares slope of log t against log n."""
    xs = [math.log(n) for n, _ in points]
    ys = [math.log(t) for _, t in points]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


def commit():
    r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    return r.stdout.strip() or "an unknown commit"


def recording_cost(repeats=5):
    """`kick --record all` against `kick --record none` (100 runs each, the
    default threads), interleaved in the same session so that both see the
    same machine, and the size of each run's recording."""
    times = {"none": [], "all": []}
    sizes = []
    for _ in range(repeats):
        for policy in ("none", "all"):
            with tempfile.TemporaryDirectory() as tmp:
                t = time.perf_counter()
                subprocess.run([str(BINARY), "experiment", "kick", "--record", policy, "--quiet", "--out", tmp],
                               capture_output=True, check=True, cwd=ROOT)
                times[policy].append(time.perf_counter() - t)
                if policy == "all":
                    files = list(Path(tmp, "reports", "kick", "recordings").glob("*.rrd"))
                    sizes.append(sum(f.stat().st_size for f in files) / len(files))
    med = {k: statistics.median(v) for k, v in times.items()}
    ratio = med["all"] / med["none"]
    size = statistics.median(sizes) / 1e6
    verdict = lambda ok: "within" if ok else "**over**"
    return ["## What recording costs (`kick --record all` against `--record none`)", "",
            f"{repeats} runs of each, interleaved; median wall time (s), whole experiment (100 runs, tables, plots), "
            f"measured on {commit()} (`just bench-recording` rewrites only this section):", "",
            "| `--record` | median | all runs |", "|---|---:|---|",
            *(f"| `{k}` | {med[k]:.3f} | {', '.join(f'{v:.3f}' for v in times[k])} |" for k in ("none", "all")), "",
            f"Recording everything costs **{ratio:.2f}×** the wall time of recording nothing ({verdict(ratio <= 1.6)} the 1.6× budget); "
            f"each run's recording is **{size:.3f} MB** ({verdict(size <= 0.5)} the 0.5 MB budget), "
            "a standard `.rrd` with its footer's manifests.", ""]


def peak_rss_mb(args):
    code = "import resource,subprocess,sys; r=subprocess.run(sys.argv[1:], capture_output=True, text=True); " \
           "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.stderr.write(r.stdout[-2000:]); sys.exit(r.returncode)"
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True)
    return int(r.stdout.strip()) / 1024, r.stderr


def recording_only():
    """`--recording`: measure only what recording costs and put that section
    into the existing report (replacing an earlier one), without criterion."""
    out = ROOT / "reports" / "bench" / "README.md"
    text = out.read_text() if out.exists() else "# Benchmarks\n"
    section = "\n".join(recording_cost())
    head = "## What recording costs"
    if head in text:
        before, rest = text.split(head, 1)
        after = rest.split("\n## ", 1)
        text = before + section + ("\n## " + after[1] if len(after) > 1 else "\n")
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    out.write_text(text)
    print(f"wrote the recording section of {out}")


def sections(text):
    """The report's text split at its `## ` headings: the part before the first,
    and `[(heading line, its lines up to the next heading)]` in order."""
    head, secs = [], []
    for line in text.split("\n"):
        if line.startswith("## "):
            secs.append((line, [line]))
        elif secs:
            secs[-1][1].append(line)
        else:
            head.append(line)
    return head, secs


# What a section kept from the previous report says of itself when this run
# could have written it but had nothing to write it from.
KEPT = "*Not measured in this run: kept from the report's previous version.*"


def merge(old, new):
    """The new report's sections, with every section of the old one that the
    new one does not write kept where it was: the hand-written ones (the
    history of #29's and #30's runs, the Lorenz comparison) and the groups not
    benchmarked this time, so that regenerating the report drops nothing."""
    _, old_secs = sections(old)
    head, new_secs = sections(new)
    generated = dict(new_secs)
    order = [h for h, _ in new_secs]
    out, placed = list(head), set()

    def emit(h):
        if h not in placed:
            placed.add(h)
            out.extend(generated[h])

    for h, lines in old_secs:
        if h in placed:
            continue  # written already (an earlier copy, or placed before a later section)
        if h in generated:
            for earlier in order[: order.index(h)]:
                if earlier not in placed:
                    emit(earlier)
            emit(h)
        elif h.split(" (")[0] in GENERATED and KEPT not in lines:
            out.extend([lines[0], "", KEPT, *lines[1:]])
        else:
            out.extend(lines)
    for h in order:
        if h not in placed:
            emit(h)
    return "\n".join(out)


# The headings (up to their first " (") of the sections `main` writes.
GENERATED = {"## One filter step on the pendulum", "## The further estimators", "## A model file against the built-in plant",
             "## Jacobian alone", "## Cost against the number of states", "## Monte-Carlo throughput", "## Recording",
             "## What recording costs", "## The default kick experiment", "## Peak memory"}


def main():
    if "--recording" in sys.argv[1:]:
        if not BINARY.exists():
            sys.exit(f"no release binary at {BINARY}: run `cargo build --release` first")
        return recording_only()
    e = estimates()
    if not e:
        sys.exit(f"no criterion estimates under {CRITERION}: run `cargo bench` first")
    lines = ["# Benchmarks", "", f"Generated by `just bench-report` (benches/report.py) from criterion's latest estimates in "
             f"`$CARGO_TARGET_DIR/criterion` on {platform.machine()}, {os.cpu_count()} cores. Times are criterion's mean; "
             "the HTML report is `$CARGO_TARGET_DIR/criterion/report/index.html`. Sections written by hand, and those "
             "of benchmarks not run since (marked as kept), are carried over from the report's previous version.", ""]

    step = {(f, v): t for (g, f, v), t in e.items() if g == "step"}
    if step:
        lines += ["## One filter step on the pendulum (`benches/step.rs`)", "",
                  "`cycle` is one 50 Hz sensor period (one update, five predicts) divided by 5. The floors are "
                  "hand-unrolled scalar implementations of the same EKF and UKF steps, checked to give the same "
                  "numbers as the estimators before they are timed. `predict` and `update` alone start from the "
                  "filter's own saved states along the recorded run (a filter left predicting drifts to states "
                  "nothing like a running one's); handing over a saved state costs "
                  f"{ns(step.get(('overhead/saved-state', ''), (math.nan,))[0])} (`step/overhead/saved-state`), "
                  "included in those two columns and not in the cycle. Those two time independent steps, which the CPU may "
                  "overlap; the cycle is a chain of dependent steps, as in a running filter, and is what `× floor` compares.", "",
                  "| estimator | predict | update | per step in a cycle | × floor | × floor behind `dyn` |",
                  "|---|---:|---:|---:|---:|---:|"]
        floors = {"ekf-analytic": "floor-ekf", "ekf-fd": "floor-ekf", "ukf": "floor-ukf",
                  "floor-ekf-dyn": "floor-ekf", "floor-ukf-dyn": "floor-ukf"}

        def times(name, floor):
            key, own = (f"{floor}/cycle", ""), (f"{name}/cycle", "")
            return f"{step[own][0] / step[key][0]:.2f}" if floor and key in step and own in step else ""

        for name in ["ekf-analytic", "ekf-fd", "ukf", "naive-diff", "floor-ekf", "floor-ukf", "floor-ekf-dyn",
                     "floor-ukf-dyn", "sr-ekf", "sr-ukf", "sr-ckf", "imm"]:
            get = lambda what: step.get((f"{name}/{what}", ""), (math.nan,))[0]
            cycle = get("cycle") / 5
            floor = floors.get(name)
            behind = times(name, f"{floor}-dyn" if floor and not name.startswith("floor") else None)
            if cycle == cycle:  # measured (NaN otherwise)
                lines.append(f"| `{name}` | {ns(get('predict'))} | {ns(get('update'))} | {ns(cycle)} | "
                             f"{times(name, floor)} | {behind} |")
        lines += ["", "`floor-ekf-dyn` and `floor-ukf-dyn` are the floors behind `dyn Estimator`, called and read as the "
                      "estimators are (dispatch, typed results, the innovation returned, the estimate copied out). "
                      "Their `× floor` is what the interface costs; an estimator's `× floor behind dyn` is what its "
                      "generic arithmetic and checks cost beyond that."]
        jacobian_run = any(g == "jacobian" for g, _, _ in e)
        if ("ekf-fd/predict", "") in step and ("ekf-analytic/predict", "") in step and not jacobian_run:
            d = step[("ekf-fd/predict", "")][0] - step[("ekf-analytic/predict", "")][0]
            lines += ["", f"`ekf-fd` predicts cost {ns(d)} more than `ekf-analytic`'s: its central-difference "
                          "Jacobian, 2n = 4 more evaluations of f (`benches/jacobian.rs` times the Jacobians alone; "
                          "it was not run for this report)."]
        elif ("ekf-fd/predict", "") in step and ("ekf-analytic/predict", "") in step:
            d = step[("ekf-fd/predict", "")][0] - step[("ekf-analytic/predict", "")][0]
            j = lambda k: e.get(("jacobian", k, ""), (math.nan,))[0]
            lines += ["", f"`ekf-fd` predicts cost {ns(d)} more than `ekf-analytic`'s. The difference is its Jacobian: "
                          f"central differences alone take {ns(j('central'))} (`jacobian/central`), of which its "
                          f"2n = 4 extra evaluations of f at {ns(j('transition'))} each (`jacobian/transition`) are "
                          f"{ns(4 * j('transition'))} and the steps and divisions the rest; the analytic Jacobian alone "
                          f"takes {ns(j('analytic'))}, but inside a predict its cos θ and the sin θ of f share one "
                          "`sincos` call, so there it adds little."]
        lines.append("")

    est = {f: t for (g, f, v), t in e.items() if g == "estimators"}
    if est:
        lines += ["## The further estimators (`benches/estimators.rs`)", "",
                  "Built by the registry from kick.yaml's settings and called through `dyn Estimator`, as the runner "
                  "does, along the recorded closed-loop sequence; a cycle (one update, five predicts) divided by 5. "
                  "`pf` is the regularised filter with progressive correction (1,000 particles), `enkf` 100 members.", "",
                  "| estimator | per step | ÷ `ukf` |", "|---|---:|---:|"]
        ukf = est.get("ukf/cycle", (math.nan,))[0]
        for name in ["ukf", "ckf", "iekf", "ekf-sage-husa", "ekf-akhlaghi", "enkf", "pf", "pf-bootstrap"]:
            t = est.get(f"{name}/cycle", (math.nan,))[0]
            lines.append(f"| `{name}` | {ns(t / 5)} | {t / ukf:.2f} |")
        lines.append("")
    per = {}
    for (g, f, v), t in e.items():
        if g == "per-particle":
            name, n = f.split("/")
            per.setdefault(name, {})[int(n)] = t[0]
    if per:
        sizes = sorted({n for d in per.values() for n in d})
        lines += ["Per particle (member) per step: the cycle ÷ (5·N).", "",
                  "| filter | " + " | ".join(f"N = {n:,}" for n in sizes) + " |", "|---|" + "---:|" * len(sizes)]
        for name in sorted(per):
            lines.append(f"| `{name}` | " + " | ".join(ns(per[name][n] / (5 * n)) if n in per[name] else "" for n in sizes) + " |")
        lines.append("")

    mf = {f: t for (g, f, v), t in e.items() if g == "model_file"}
    if mf:
        lines += [
            "## A model file against the built-in plant (`benches/model_file.rs`, #26)",
            "",
            "One second of the recorded kick run (50 predicts, 10 updates) with kick.yaml's settings, on the built-in pendulum and on `plants/pendulum.yaml`, which computes the same numbers (crates/sim/tests/model_file.rs); the budget is 3×.",
            "",
            "| estimator | built-in | model file | × built-in |",
            "|---|---:|---:|---:|",
        ]
        for name in ["ekf-analytic", "ukf"]:
            b, m = mf.get(f"{name}/builtin/50-steps"), mf.get(f"{name}/file/50-steps")
            if b and m:
                lines.append(f"| `{name}` | {ns(b[0] / 50)} per step | {ns(m[0] / 50)} per step | {m[0] / b[0]:.2f} |")
        lines.append("")
        lines.append("The kick's wall time on the file against the built-in (budget 1.5×): `python3 tools/model_file_wall.py` (in `just bench-model-file`).")
        lines.append("")

    jac = {f: t for (g, f, v), t in e.items() if g == "jacobian"}
    if jac:
        lines += ["## Jacobian alone (`benches/jacobian.rs`)", "", "| method | time |", "|---|---:|"]
        for k in ["analytic", "central", "forward", "transition"]:
            if k in jac:
                lines.append(f"| {k} | {ns(jac[k][0])} |")
        lines.append("")

    sc = {}
    for (g, f, v), t in e.items():
        if g == "scaling":
            sc.setdefault(f, []).append((int(v), t[0]))
    if sc:
        ns_all = sorted({n for pts in sc.values() for n, _ in pts})
        lines += ["## Cost against the number of states (`benches/scaling.rs`)", "",
                  "One predict + update per step on a chain of n/2 coupled pendulums, every angle measured "
                  "(so m = n/2). nalgebra: `ekf-analytic` and `ukf`, sizes fixed at compile time; faer: `ekf-faer` "
                  "and `ukf-faer`, the same equations on faer's kernels with buffers allocated once. Exponent: "
                  "least-squares slope of log t against log n for n ≥ 8.", "",
                  "| filter/backend | " + " | ".join(f"n = {n}" for n in ns_all) + " | exponent |",
                  "|---|" + "---:|" * (len(ns_all) + 1)]
        for name in sorted(sc):
            pts = dict(sorted(sc[name]))
            big = [(n, t) for n, t in pts.items() if n >= 8]
            expo = f"{fit_exponent(big):.2f}" if len(big) >= 2 else ""
            lines.append(f"| {name} | " + " | ".join(ns(pts[n]) if n in pts else "" for n in ns_all) + f" | {expo} |")
        lines.append("")
        for f in ["ekf", "ukf"]:
            fa, na = dict(sc.get(f"{f}-faer", [])), dict(sc.get(f"{f}-nalgebra", []))
            common = [n for n in ns_all if n in fa and n in na]
            if common:
                ratios = ", ".join(f"n = {n}: {fa[n] / na[n]:.2f}×" for n in common)
                lines.append(f"faer ÷ nalgebra, {f.upper()}: {ratios}.")
        lines.append("")

    mc = {f: t for (g, f, v), t in e.items() if g == "monte_carlo"}
    if mc:
        lines += ["## Monte-Carlo throughput (`benches/monte_carlo.rs`)", "",
                  "Whole closed-loop kick runs (four estimators × 500 steps each), recording off.", "",
                  "| threads | runs/s |", "|---|---:|"]
        rates = {}
        for k, (t, _, elems) in sorted(mc.items()):
            rates[k] = (elems or 1) / (t * 1e-9)
            lines.append(f"| {k.split('/')[-1].removesuffix('-threads')} | {rates[k]:.0f} |")
        one = [r for k, r in rates.items() if k.endswith("/1-threads")]
        many = [r for k, r in rates.items() if not k.endswith("/1-threads")]
        if one and many:
            lines += ["", f"Speed-up from 1 to {os.cpu_count()} threads: {max(many) / one[0]:.2f}×."]
        lines.append("")

    rec = {f: t for (g, f, v), t in e.items() if g == "recording"}
    if rec:
        lines += ["## Recording (`benches/recording.rs`)", ""]
        for k, (t, _, elems) in rec.items():
            lines.append(f"One kick-run recording ({elems} estimator-steps): {ns(t)}, i.e. {(elems or 1) / (t * 1e-9) / 1e6:.2f} M timesteps/s.")
        lines.append("")

    if BINARY.exists():
        lines += recording_cost()
        with tempfile.TemporaryDirectory() as tmp:
            r = subprocess.run([str(BINARY), "experiment", "kick", "--out", tmp], capture_output=True, text=True, cwd=ROOT)
            timing = [l for l in r.stdout.splitlines() if " rows in " in l]
            lines += ["## The default kick experiment", "", "`estlab experiment kick` (100 runs, recording all, tables and plots), wall time and where it goes:", "",
                      "```", *(timing or [r.stderr.strip()]), "```", ""]
            small, _ = peak_rss_mb([str(BINARY), "experiment", "kick", "--runs", "100", "--record", "none", "--quiet", "--out", tmp])
            big, _ = peak_rss_mb([str(BINARY), "experiment", "kick", "--runs", "10000", "--record", "none", "--quiet", "--out", tmp])
            lines += ["## Peak memory", "", "Peak resident memory of `estlab experiment kick --record none` (per-step data streamed to Parquet, per-run metrics kept):", "",
                      "| runs | peak RSS (MB) |", "|---:|---:|", f"| 100 | {small:.0f} |", f"| 10,000 | {big:.0f} |", "",
                      f"Ratio: {big / small:.2f}×.", ""]
    out = ROOT / "reports" / "bench" / "README.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    text = "\n".join(lines)
    out.write_text(merge(out.read_text(), text) if out.exists() else text)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
