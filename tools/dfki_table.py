#!/usr/bin/env python3
"""The DFKI rig's identification table (issue #27, point 4), from the outputs of
`just identify-dfki`: the five parameters fitted on the three logs jointly set
against the published values (data/fixtures/dfki/system_identification.txt),
and leave-one-out: each log scored at the published parameters and at those
fitted on the other two. Writes reports/identify-dfki/README.md (or, given a
folder, that folder's identify-dfki/README.md). Standard library only.

    python3 tools/dfki_table.py [REPORTS]"""

import csv
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REPORTS = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "reports"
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
        "(the five parameters of `dfki-pendulum` fitted by the UKF's innovation likelihood, "
        "5 noise seeds of each log; [docs/identification.md](../../docs/identification.md)). "
        "The UKF, not the EKF: the EKF's likelihood on this rig is rough in its parameters and "
        "noise scales (the Coulomb friction's slope at zero velocity; docs/tuning.md, "
        "crates/tune/tests/likelihood_roughness.rs), which leaves its Hessian and profiles noise. "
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
    # What is left: read off the joint fit and the lag probe.
    val = {p["parameter"]: float(p["value"]) for p in params}
    corr = None
    md = (joint / "identification.md").read_text()
    m = re.search(r"\| `inertia` \| 1\.000 \| ([-0-9.]+) \|", md)
    if m:
        corr = float(m.group(1))
    w0_pub = (9.81 * pub["m*cx"] / pub["J"]) ** 0.5
    w0_fit = (9.81 * val["mass_offset"] / val["inertia"]) ** 0.5
    after = [c for c in checks if c["parameters"] == "identified"]
    white = ", ".join(f"{c['whiteness_rejected']} of {c['whiteness_runs']}" for c in after)
    white0 = ", ".join(
        f"{c['whiteness_rejected']} of {c['whiteness_runs']}" for c in checks if c["parameters"] == "start"
    )
    lag_dir = REPORTS / "identify-dfki-lag"
    out += ["## What is left", ""]
    out.append(
        f"- **The logged torque moves the link less than the published model says, but not as a plain "
        f"gain would.** J and m·c_x come out {val['inertia'] / pub['J']:.1f} and "
        f"{val['mass_offset'] / pub['m*cx']:.1f} times the published values"
        + (f" (correlated {corr:.2f})" if corr is not None else "")
        + f", while the Coulomb friction stays near its value ({val['coulomb'] / pub['Fc']:.2f}×) and the "
        f"offset's interval covers the published one. A motor delivering a fraction 1/k of the logged "
        f"torque would scale all five parameters by k alike; here the link behaves, against the logged "
        f"torque, as if {val['inertia'] / pub['J']:.1f} times heavier while its friction does not change, "
        f"and gravity's pull per unit inertia rises by {100 * (w0_fit ** 2 / w0_pub ** 2 - 1):.0f} % "
        f"(small-angle frequency {w0_fit:.2f} rad/s against {w0_pub:.2f}). The data point at the torque "
        f"path — what the logged torque column is before it reaches the link — rather than at the "
        f"friction model; a measured torque would settle it."
    )
    out.append(
        f"- **Viscous friction is pushed to zero** (bounded above at {fmt(params[2]['hi'])} N·m·s against the "
        f"published {fmt(pub['Fv'])}): the losses these logs see are Coulomb-like."
    )
    out.append(
        f"- **The innovations are not white:** Ljung–Box rejects {white} seeds on the three logs "
        f"after the fit ({white0} at the published values), and the NIS on the DDP swing-up falls "
        f"below its band (its S too large: the filter's `q_scale` 1 is more process noise than the fitted model needs there; `--with-q` fits it)."
    )
    if lag_dir.exists():
        lp = {p["parameter"]: p for p in rows(lag_dir / "identification.csv")}
        lc = [c for c in rows(lag_dir / "identification_checks.csv") if c["parameters"] == "identified"]
        lw = ", ".join(f"{c['whiteness_rejected']} of {c['whiteness_runs']}" for c in lc)
        lag = lp["actuator.lag"]
        out.append(
            f"- **Motor dynamics are the next suspect.** With a first-order torque lag in the filters' model "
            f"(`plants/dfki-pendulum-lag.yaml`, fitted with J, m·c_x, F_c and the offset; viscous at its "
            f"published value), the lag comes out {1000 * float(lag['value']):.0f} ms "
            f"[{1000 * float(lag['lo']):.1f}, {1000 * float(lag['hi']):.0f}] ms (Wald) — barely determined — "
            f"and the rejections fall to {lw}; J and m·c_x stay at {float(lp['inertia']['value']) / pub['J']:.1f} and "
            f"{float(lp['mass_offset']['value']) / pub['m*cx']:.1f} times the published values: the lag is a small "
            f"effect beside the torque's scale (`reports/identify-dfki-lag/`)."
        )
    out.append("")
    joint.joinpath("README.md").write_text("\n".join(out))
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
