"""Independent read-back of estlab recordings with the pinned rerun-sdk.

    python3 tests/read_rrd.py check   REPORTS_DIR RUNS_PARQUET EXPERIMENT SENSOR_EVERY
    python3 tests/read_rrd.py compare REPORTS_DIR_A REPORTS_DIR_B

`check` verifies the layout and the values against runs.parquet; `compare`
verifies that two recordings of the same seed hold the same data (row and chunk
ids are time-based and are ignored). Exits non-zero with a message on failure.
"""

import math
import sys
import warnings
from pathlib import Path

import pyarrow.parquet as pq
import rerun.experimental as rrx

TIMELINES = {"step", "sim_time"}
# The estimators that adapt R (their runs carry r_theta), by registry name.
ADAPTIVE = {"ekf-sage-husa", "ekf-akhlaghi"}
# crates/sim/src/style.rs: PALETTE (estimator i has PALETTE[i % 10]) and the
# multiple-model tint's target, MANOEUVRE in crates/recording/src/run.rs.
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
MANOEUVRE = (255, 0, 255)


def rgba_u32(rgb, a):
    return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | a


def check_series(path, name, ent, series, label, rows, runs, col):
    """Entity `name` has a series `label` whose value at each of `rows`'
    steps is runs.parquet's `col` there."""
    if label not in series:
        fail(f"{path}: no {name} series {label}: {series}")
    a = series.index(label)
    for i in rows:
        got = ent["rows"][runs["step"][i]]["Scalars:scalars"][a]
        if got != runs[col][i]:
            fail(f"{path}: {name} {label} step {runs['step'][i]}: {got} != {runs[col][i]}")


def check_modes(path, ents, runs, by, scenario, seed, order):
    """An IMM's mode probabilities: a series per (filter, mode) under
    /imm/mode_p equal to runs.parquet's mode_p_<i>, and its plant sketch tinted
    at every step from its colour (μ0 = 1) to MANOEUVRE (μ0 = 0)."""
    modes = sorted(k for k in runs if k.startswith("mode_p_"))
    with_modes = [e for e in order if any(runs[modes[0]][i] is not None for i in by[(scenario, seed, e)])]
    if not with_modes:
        fail(f"{path}: runs.parquet has {modes} but no estimator logged them")
    ent = ents.get("/imm/mode_p")
    series = (ent or {}).get("static", {}).get("SeriesLines:names") or []
    plant = ents["/plant"]
    if "LineStrips2D:colors" in plant["static"]:
        fail(f"{path}: /plant has static colours, which would shadow the IMM's tint")
    for est in with_modes:
        e = order.index(est)
        for m, col in enumerate(modes):
            label = f"{est} μ{m}"
            rows = [i for i in by[(scenario, seed, est)] if runs[col][i] is not None]
            if not rows:
                continue
            check_series(path, "/imm/mode_p", ent, series, label, rows, runs, col)
        for i in by[(scenario, seed, est)]:
            k, mu0 = runs["step"][i], runs[modes[0]][i]
            colors = plant["rows"][k]["LineStrips2D:colors"]
            per = len(colors) // (1 + len(order))
            base = PALETTE[e % len(PALETTE)]
            if mu0 is None or not math.isfinite(mu0):
                want = base
            else:
                w = min(max(1.0 - mu0, 0.0), 1.0)
                want = tuple(base[c] * (1 - w) + MANOEUVRE[c] * w for c in range(3))
            for got in colors[(1 + e) * per:(2 + e) * per]:
                rgb = ((got >> 24) & 255, (got >> 16) & 255, (got >> 8) & 255)
                if any(abs(g - w) > 0.5 + 1e-9 for g, w in zip(rgb, want)) or got & 255 != 200:
                    fail(f"{path}: /plant {est} step {k}: colour {got:#010x}, expected {want} (μ0 = {mu0})")
    for e, est in enumerate(order):
        if est in with_modes:
            continue
        for k, row in plant["rows"].items():
            colors = row["LineStrips2D:colors"]
            per = len(colors) // (1 + len(order))
            if colors[(1 + e) * per:(2 + e) * per] != [rgba_u32(PALETTE[e % len(PALETTE)], 200)] * per:
                fail(f"{path}: /plant {est} step {k}: tinted, but it has no modes")


def fail(msg):
    print(f"read_rrd: {msg}", file=sys.stderr)
    sys.exit(1)


def canonical(v):
    """NaN-safe value for comparisons (NaN != NaN)."""
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if isinstance(v, list):
        return [canonical(x) for x in v]
    if isinstance(v, dict):
        return {k: canonical(x) for k, x in v.items()}
    return v


def missing(v):
    """A value the recording or runs.parquet leaves undefined (canonical NaN, NaN, null)."""
    return v is None or v == "nan" or (isinstance(v, float) and math.isnan(v))


def load(path):
    """entity -> {"static": {component: values}, "rows": {step: {component: values}}}"""
    # A standard file (with its footer's manifests) loads as a store; a legacy
    # one warns and refuses store().
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            rrx.RrdReader(path).store()
        except Exception as e:  # noqa: BLE001 - any failure is the file's
            fail(f"{path}: RrdReader(path).store() failed: {e}")
    reader = rrx.RrdReader(path)
    recs = reader.recordings()
    if len(recs) != 1:
        fail(f"{path}: {len(recs)} recordings, expected 1")
    out = {}
    for chunk in reader.stream().to_chunks():
        ent = out.setdefault(chunk.entity_path, {"static": {}, "rows": {}, "timelines": set()})
        batch = chunk.to_record_batch().to_pydict()
        data = {k: v for k, v in batch.items() if k not in ("rerun.controls.RowId", "step", "sim_time")}
        if chunk.is_static:
            for k, v in data.items():
                ent["static"][k] = canonical(v[-1])
            continue
        ent["timelines"] |= set(chunk.timeline_names)
        for i, step in enumerate(batch["step"]):
            sim = batch["sim_time"][i]
            row = ent["rows"].setdefault(step, {})
            row["sim_time"] = sim.total_seconds() if hasattr(sim, "total_seconds") else sim
            for k, v in data.items():
                row[k] = canonical(v[i])
    return recs[0], out


def blueprint(path):
    """The blueprint stored in a recording file: entity -> {component: value}."""
    reader = rrx.RrdReader(path)
    stores = reader.blueprints()
    if len(stores) != 1:
        fail(f"{path}: {len(stores)} blueprints, expected 1")
    out = {}
    for chunk in reader.stream(store=stores[0]).to_chunks():
        batch = chunk.to_record_batch().to_pydict()
        ent = out.setdefault(chunk.entity_path, {})
        for k, v in batch.items():
            if k not in ("rerun.controls.RowId", "blueprint"):
                ent[k] = v[-1]
    return out


def views(bp, cls):
    """The views of a class: {display name: (view path, its entity)}."""
    return {
        e["ViewBlueprint:display_name"][0]: (p, e)
        for p, e in bp.items()
        if e.get("ViewBlueprint:class_identifier") == [cls]
    }


def check_layout(path, ents, estimators):
    """What the viewer shows: no time series legend over the data, a phase
    view framed on the run, a plant view whose estimator labels do not sit on
    each other, and the run's verdict and experiment file as documents."""
    bp = blueprint(path)
    for name, (p, _) in views(bp, "TimeSeries").items():
        legend = bp.get(f"{p}/PlotLegend", {}).get("PlotLegend:visible")
        if legend != [False]:
            fail(f"{path}: time series '{name}' shows its legend over the data ({legend})")
    spatial = views(bp, "2D")
    phase = [v for n, v in spatial.items() if n.startswith("phase")]
    if len(phase) != 1:
        fail(f"{path}: phase views {sorted(spatial)}")
    bounds = bp.get(f"{phase[0][0]}/VisualBounds2D", {}).get("VisualBounds2D:range")
    if not bounds:
        fail(f"{path}: the phase view has no bounds (it is framed on everything, the run sits in a corner)")
    (x0, x1), (y0, y1) = bounds[0]["x_range"], bounds[0]["y_range"]
    truth = [pt for row in ents.get("/phase", {}).get("rows", {}).values()
             for pt in row["Points2D:positions"]]
    xs, ys = [p[0] for p in truth], [p[1] for p in truth]
    if not truth or min(xs) < x0 or max(xs) > x1 or min(ys) < y0 or max(ys) > y1:
        fail(f"{path}: the run's truth leaves the phase view's bounds {bounds}")
    # The run fills the frame: at least half of each axis, and a box the
    # view's shape (1–4 times as wide as tall), since both axes share a scale.
    if (max(xs) - min(xs)) < 0.5 * (x1 - x0) or (max(ys) - min(ys)) < 0.5 * (y1 - y0):
        fail(f"{path}: the run fills little of the phase view ({min(xs)}..{max(xs)} in {x0}..{x1}, {min(ys)}..{max(ys)} in {y0}..{y1})")
    if not 1.0 <= (x1 - x0) / (y1 - y0) <= 4.0:
        fail(f"{path}: the phase view's frame is {x1 - x0} by {y1 - y0}: a sliver")
    for e, ent in ents.items():
        if (e == "/plant" or e.startswith("/plant/")) and e != "/plant/key" and any(k.endswith(":labels") for k in ent["static"]):
            fail(f"{path}: {e} is labelled on the sketch (the labels sit on each other)")
    key = ents.get("/plant/key", {}).get("static", {})
    labels, pos = key.get("Points2D:labels"), key.get("Points2D:positions")
    if sorted(labels or []) != sorted(estimators) or len(pos) != len(labels):
        fail(f"{path}: colour key {labels}, expected {estimators}")
    plant = [v for n, v in spatial.items() if not n.startswith("phase")][0][0]
    (_, _), (py0, py1) = [(r["x_range"], r["y_range"]) for r in bp[f"{plant}/VisualBounds2D"]["VisualBounds2D:range"]][0]
    gaps = sorted(p[1] for p in pos)
    if any(b - a < (py1 - py0) / (len(pos) + 2) for a, b in zip(gaps, gaps[1:])):
        fail(f"{path}: the key's labels are closer than a row apart: {gaps}")
    docs = {n for n in views(bp, "TextDocument")}
    if docs != {"this run", "experiment file", "resolved config"}:
        fail(f"{path}: text views {docs}")
    run = ents.get("/about/run", {}).get("static", {}).get("TextDocument:text", [""])[0]
    if not all(f"`{e}`" in run for e in estimators) or "lowest RMSE" not in run:
        fail(f"{path}: the run's verdict does not name every estimator: {run[:200]}")
    yaml = ents.get("/about/experiment", {}).get("static", {}).get("TextDocument:text", [""])[0]
    if "description:" not in yaml or "scenarios:" not in yaml:
        fail(f"{path}: the experiment file is missing: {yaml[:200]}")
    config = ents.get("/__properties/config", {}).get("static", {}).get("TextDocument:text", [""])[0]
    if not config.startswith(f"experiment: ") or "\nscenarios:" not in config or "\nestimators:" not in config:
        fail(f"{path}: the resolved-config property is {config[:80]}")


def check(reports, runs_parquet, experiment, every):
    runs = pq.read_table(runs_parquet).to_pydict()
    n = len(runs["step"])
    by = {}
    for i in range(n):
        key = (runs["scenario"][i], runs["seed"][i], runs["estimator"][i])
        by.setdefault(key, []).append(i)
    pairs = sorted({(s, seed) for (s, seed, _) in by})
    files = sorted(p.name for p in (Path(reports) / "recordings").glob("*.rrd"))
    expected = sorted(f"{s}_seed{seed:04d}.rrd" for s, seed in pairs)
    if files != expected:
        fail(f"recording files {files} != expected {expected}")
    for scenario, seed in pairs:
        path = Path(reports) / "recordings" / f"{scenario}_seed{seed:04d}.rrd"
        rec, ents = load(path)
        if rec.recording_id != f"{experiment}-{scenario}-seed{seed:04d}":
            fail(f"{path}: recording id {rec.recording_id}")
        if rec.application_id != f"estlab-{experiment}":
            fail(f"{path}: application id {rec.application_id}")
        # The viewer lists a recording by its name (not `<unknown>`) and shows
        # its properties.
        info = ents.get("/__properties", {}).get("static", {}).get("RecordingInfo:name")
        if info != [f"{experiment} · {scenario} · seed {seed}"]:
            fail(f"{path}: recording name {info}")
        for key, want in [("experiment", experiment), ("scenario", scenario), ("seed", str(seed))]:
            got = ents.get(f"/__properties/{key}", {}).get("static", {}).get("TextDocument:text")
            if got != [want]:
                fail(f"{path}: property {key} = {got}, expected {want}")
        for name, ent in ents.items():
            if ent["rows"] and ent["timelines"] != TIMELINES:
                fail(f"{path}{name}: timelines {ent['timelines']}, expected {TIMELINES}")
        estimators = sorted({e for (s, sd, e) in by if s == scenario and sd == seed})
        check_layout(path, ents, estimators)
        # One entity per quantity, a series per estimator: /theta holds the
        # first loop's truth, then x̂, x̂ − 2σ, x̂ + 2σ of each estimator (NaN
        # where it has no estimate); /omega the same; /adapted/r_theta a
        # series per adaptive filter.
        theta, omega = ents.get("/theta"), ents.get("/omega")
        if theta is None or omega is None:
            fail(f"{path}: no /theta or /omega")
        names = theta["static"].get("SeriesLines:names") or []
        if not names or names[0] != "truth" or len(names) != 1 + 3 * len(estimators):
            fail(f"{path}: /theta series names {names}")
        # The truth shown is that of the first estimator's loop.
        for i in by[(scenario, seed, names[1])]:
            got = theta["rows"][runs["step"][i]]["Scalars:scalars"][0]
            if got != runs["theta_true"][i]:
                fail(f"{path}: /theta truth step {runs['step'][i]}: {got} != {runs['theta_true'][i]}")
        for est in estimators:
            rows = by[(scenario, seed, est)]
            if est not in names:
                fail(f"{path}: /theta has no series {est}: {names}")
            j = names.index(est)
            finite = sorted(k for k, r in theta["rows"].items() if not missing(r["Scalars:scalars"][j]))
            if finite != [runs["step"][i] for i in rows if not missing(runs["theta_hat"][i])]:
                fail(f"{path}: /theta has {est} on {len(finite)} steps, expected one per step ({len(rows)})")
            for i in rows:
                k = runs["step"][i]
                hat, ptt = runs["theta_hat"][i], runs["p_tt"][i]
                if missing(hat):
                    continue
                got = theta["rows"][k]["Scalars:scalars"][j:j + 3]
                want = [hat, hat - 2 * math.sqrt(ptt), hat + 2 * math.sqrt(ptt)]
                if got != want:
                    fail(f"{path}: /theta {est} step {k}: {got} != runs.parquet {want}")
                if abs(theta["rows"][k]["sim_time"] - runs["t"][i]) > 1e-9:
                    fail(f"{path}: /theta step {k}: sim_time {theta['rows'][k]['sim_time']} != t {runs['t'][i]}")
                om = omega["rows"][k]["Scalars:scalars"][j]
                if om != runs["omega_hat"][i]:
                    fail(f"{path}: /omega {est} step {k}: {om} != {runs['omega_hat'][i]}")
            # An adaptive filter's R: one point per step where runs.parquet has it.
            if est in ADAPTIVE and "r_theta" not in runs:
                fail(f"{runs_parquet}: {est} adapts R, but runs.parquet has no r_theta column")
            if "r_theta" in runs:
                have = [i for i in rows if runs["r_theta"][i] is not None]
                ent = ents.get("/adapted/r_theta")
                series = (ent or {}).get("static", {}).get("SeriesLines:names") or []
                label = f"{est} r_theta"
                if not have:
                    if label in series:
                        fail(f"{path}: /adapted/r_theta has a series for {est}, which does not adapt")
                    continue
                check_series(path, "/adapted/r_theta", ent, series, label, have, runs, "r_theta")
        if any(k.startswith("mode_p_") for k in runs):
            check_modes(path, ents, runs, by, scenario, seed, names[1::3])
        first = by[(scenario, seed, estimators[0])]
        z_steps = sorted(ents["/theta/z"]["rows"])
        want_steps = [runs["step"][i] for i in first if runs["z"][i] is not None]
        if z_steps != want_steps or any(k % every for k in z_steps):
            fail(f"{path}: measurement points on steps {z_steps[:8]}…, expected {want_steps[:8]}…")
        for i in first:
            if runs["z"][i] is not None:
                got = ents["/theta/z"]["rows"][runs["step"][i]]["Scalars:scalars"]
                if got != [runs["z"][i]]:
                    fail(f"{path}: z at step {runs['step'][i]}: {got} != {runs['z'][i]}")
    summary = Path(reports) / "summary.rrd"
    rec, ents = load(summary)
    if rec.recording_id != f"{experiment}-summary" or not any(e.endswith("/anees/band") for e in ents):
        fail(f"{summary}: unexpected content ({rec.recording_id}, {sorted(ents)[:5]})")
    bp = blueprint(summary)
    for name, (p, _) in views(bp, "TimeSeries").items():
        if bp.get(f"{p}/PlotLegend", {}).get("PlotLegend:visible") != [False]:
            fail(f"{summary}: time series '{name}' shows its legend over the data")
    every_label = sorted({e for (_, _, e) in by})
    if sorted(ents.get("/key", {}).get("static", {}).get("Points2D:labels") or []) != every_label:
        fail(f"{summary}: no colour key for {every_label}")
    print(f"read_rrd: {len(pairs)} recordings and summary.rrd match {runs_parquet}")


def compare(a, b):
    fa = sorted((Path(a) / "recordings").glob("*.rrd")) + [Path(a) / "summary.rrd"]
    for f in fa:
        g = Path(b) / f.relative_to(a)
        ra, ea = load(f)
        rb, eb = load(g)
        if ra.recording_id != rb.recording_id or ea != eb:
            diff = sorted(k for k in set(ea) | set(eb) if ea.get(k) != eb.get(k))
            fail(f"{f} and {g} hold different data (entities {diff[:5]})")
    print(f"read_rrd: {len(fa)} recordings hold identical data")


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "check":
        check(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]))
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        fail(__doc__)
