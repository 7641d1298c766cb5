"""Independent read-back of estlab recordings with the pinned rerun-sdk.

    python3 tests/read_rrd.py check   REPORTS_DIR RUNS_PARQUET EXPERIMENT SENSOR_EVERY
    python3 tests/read_rrd.py compare REPORTS_DIR_A REPORTS_DIR_B

`check` verifies the layout and the values against runs.parquet; `compare`
verifies that two recordings of the same seed hold the same data (row and chunk
ids are time-based and are ignored). Exits non-zero with a message on failure.
"""

import math
import sys
from pathlib import Path

import pyarrow.parquet as pq
import rerun.experimental as rrx

TIMELINES = {"step", "sim_time"}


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


def load(path):
    """entity -> {"static": {component: values}, "rows": {step: {component: values}}}"""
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
        for est in estimators:
            rows = by[(scenario, seed, est)]
            theta = ents.get(f"/theta/{est}")
            if theta is None:
                fail(f"{path}: no /theta/{est}")
            if sorted(theta["rows"]) != [runs["step"][i] for i in rows]:
                fail(f"{path}: /theta/{est} has {len(theta['rows'])} rows, expected one per step ({len(rows)})")
            for i in rows:
                k = runs["step"][i]
                got = theta["rows"][k]["Scalars:scalars"]
                hat, ptt = runs["theta_hat"][i], runs["p_tt"][i]
                want = [hat, hat - 2 * math.sqrt(ptt), hat + 2 * math.sqrt(ptt)]
                if got != want:
                    fail(f"{path}: /theta/{est} step {k}: {got} != runs.parquet {want}")
                if abs(theta["rows"][k]["sim_time"] - runs["t"][i]) > 1e-9:
                    fail(f"{path}: /theta/{est} step {k}: sim_time {theta['rows'][k]['sim_time']} != t {runs['t'][i]}")
                om = ents[f"/omega/{est}"]["rows"][k]["Scalars:scalars"][0]
                if om != runs["omega_hat"][i]:
                    fail(f"{path}: /omega/{est} step {k}: {om} != {runs['omega_hat'][i]}")
            names = theta["static"].get("SeriesLines:names")
            if not names or names[0] != est:
                fail(f"{path}: /theta/{est} series names {names}")
            # An adaptive filter's R: one point per step where runs.parquet has it.
            if "r_theta" in runs:
                have = [i for i in rows if runs["r_theta"][i] is not None]
                ent = ents.get(f"/adapted/r_theta/{est}")
                if not have:
                    if ent is not None:
                        fail(f"{path}: /adapted/r_theta/{est} for a filter that does not adapt")
                    continue
                if ent is None:
                    fail(f"{path}: no /adapted/r_theta/{est}")
                for i in have:
                    got = ent["rows"][runs["step"][i]]["Scalars:scalars"]
                    if got != [runs["r_theta"][i]]:
                        fail(f"{path}: /adapted/r_theta/{est} step {runs['step'][i]}: {got} != {runs['r_theta'][i]}")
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
