#!/usr/bin/env python3
"""The DFKI rig's identification table (issue #27, point 4), from the outputs of
`just identify-dfki`: the five parameters fitted on the three logs jointly set
against the published values (data/fixtures/dfki/system_identification.txt),
and leave-one-out: each log scored at the published parameters and at those
fitted on the other two. Writes reports/identify-dfki/README.md. Standard
library only; run from the repository root."""

import csv
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REPORTS = ROOT / "reports"
PUBLISHED_KEYS = {
    "inertia": "J",
    "mass_offset": "m*cx",
    "viscous": "Fv",
    "coulomb": "Fc",
    "offset": "offset",
}
LOO = [
    ("energy_shaping_swingup", "identify-dfki-loo-energy"),
    ("ddp_swingup", "identify-dfki-loo-ddp"),
    ("pd_system_identification", "identify-dfki-loo-pd"),
]


def published():
    text = (ROOT / "data/fixtures/dfki/system_identification.txt").read_text()
    values = {}
    for line in text.splitlines():
        m = re.match(r"\s*([A-Za-z*]+)\s*=\s*([-+0-9.e]+)\s*$", line)
        if m:
            values[m.group(1)] = float(m.group(2))
    return values


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def fmt(v, digits=4):
    if v == "" or v is None:
        return "—"
    return f"{float(v):.{digits}g}"


def main():
    pub = published()
    joint = REPORTS / "identify-dfki"
    params = rows(joint / "identification.csv")
    out = ["# The DFKI rig identified from its three logs", ""]
    out.append(
        "Written by `python3 tools/dfki_table.py` from the outputs of `just identify-dfki` "
        "(the five parameters of `dfki-pendulum` fitted by the EKF's innovation likelihood, "
        "5 noise seeds of each log; [docs/identification.md](../../docs/identification.md)). "
        "The published values are `data/fixtures/dfki/system_identification.txt`."
    )
    out += ["", "## Fitted on the three logs jointly", ""]
    out.append("| parameter | unit | published | identified | 95 % profile interval | identified ÷ published |")
    out.append("|---|---|---:|---:|---|---:|")
    for p in params:
        pv = pub[PUBLISHED_KEYS[p["parameter"]]]
        lo, hi = p["lo"], p["hi"]
        interval = f"[{fmt(lo)}, {fmt(hi)}]"
        value = fmt(p["value"]) if p["identifiable"] == "true" else f"({fmt(p['value'])})"
        out.append(
            f"| `{p['parameter']}` | {p['unit']} | {fmt(pv)} | {value} | {interval} | {float(p['value']) / pv:.3g} |"
        )
    checks = rows(joint / "identification_checks.csv")
    out += ["", "| log | parameters | ℓ per reading | NIS | whiteness rejected | RMSE ω (rad/s) |", "|---|---|---:|---:|---|---:|"]
    for c in checks:
        out.append(
            f"| `{c['log']}` | {'published' if c['parameters'] == 'start' else 'identified'} | {fmt(c['loglik_per_reading'])} | "
            f"{fmt(c['nis'], 3)} | {c['whiteness_rejected']} of {c['whiteness_runs']} | {fmt(c['rmse_omega'])} ± {fmt(c['rmse_omega_ci95'], 2)} |"
        )
    out += ["", "## Leave one out", ""]
    out.append(
        "Each log left out in turn: the parameters fitted on the other two (Wald intervals, "
        "`--intervals wald`), the left-out log scored at the published and at the fitted values."
    )
    out += ["", "| left out | ℓ per reading, published | ℓ per reading, fitted on the others | RMSE ω published (rad/s) | RMSE ω fitted (rad/s) | change |", "|---|---:|---:|---:|---:|---:|"]
    ok_ll = True
    rb, ra = [], []
    for log, name in LOO:
        c = [r for r in rows(REPORTS / name / "identification_checks.csv") if r["data"] == "validation"]
        start = next(r for r in c if r["parameters"] == "start")
        fitted = next(r for r in c if r["parameters"] == "identified")
        lb, la = float(start["loglik_per_reading"]), float(fitted["loglik_per_reading"])
        b, a = float(start["rmse_omega"]), float(fitted["rmse_omega"])
        ok_ll &= la > lb
        rb.append(b)
        ra.append(a)
        out.append(f"| `{log}` | {lb:.4f} | {la:.4f} | {b:.4f} | {a:.4f} | {100 * (a / b - 1):+.1f} % |")
    mb, ma = sum(rb) / len(rb), sum(ra) / len(ra)
    out += [
        "",
        f"Mean RMSE ω over the left-out logs: {mb:.4f} rad/s at the published parameters, {ma:.4f} at the fitted ones ({100 * (ma / mb - 1):+.1f} %).",
        "",
        "Issue #27's requirements on the left-out logs: the log-likelihood per reading above the published parameters' on every one — "
        + ("**met**" if ok_ll else "**not met**")
        + "; the mean velocity RMSE at least 10 % below theirs — "
        + ("**met**" if ma <= 0.9 * mb else "**not met**")
        + ".",
        "",
    ]
    joint.joinpath("README.md").write_text("\n".join(out))
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
