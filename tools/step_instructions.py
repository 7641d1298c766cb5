#!/usr/bin/env python3
"""Instructions per filter step of the step benchmark's `cycle`, counted by
valgrind's callgrind: the same count for the same binary whatever else the
machine is doing, where wall time here moves by ±20 % from minute to minute.

    python3 tools/step_instructions.py ekf-analytic floor-ekf imm

Builds the step benchmark (release, the one profile), runs each
`step/NAME/cycle` under callgrind for a short `--profile-time`, and divides the
instructions of criterion's timing loop (everything it calls included) by the
steps it ran: five per cycle, a cycle counted by the estimator's update calls
(for the floors, which are inlined into the loop: `sincos` calls ÷ 5 for
`floor-ekf`, `ScalarUkf` predicts ÷ 5 for `floor-ukf`). Instructions are not
time (a library call's latency is not in them), but a change that removes work
shows here exactly. Needs valgrind (callgrind_annotate).
"""
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def step_executable():
    out = subprocess.run(
        ["cargo", "bench", "--bench", "step", "--locked", "--no-run", "--message-format=json"],
        cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for line in out.splitlines():
        m = json.loads(line)
        if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "step" and m.get("executable"):
            return m["executable"]
    sys.exit("no step benchmark executable in cargo's output")


def per_step(exe, name, workdir):
    out = Path(workdir) / f"callgrind.{name}"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", exe,
                    "--bench", f"^step/{name}/cycle$", "--profile-time", "2"],
                   cwd=workdir, capture_output=True, check=True)
    tree = subprocess.run(["callgrind_annotate", "--tree=calling", str(out)],
                          capture_output=True, text=True, check=True).stdout.splitlines()
    for i, line in enumerate(tree):
        if "*  ???:criterion::bencher::Bencher<M>::iter" not in line:
            continue
        total, cycles = int(line.split()[0].replace(",", "")), None
        for callee in tree[i + 1:]:
            m = re.match(r"\s*([\d,]+) .*>\s+(.*) \(([\d,]+)x\)", callee)
            if not m:
                break
            cost, what, calls = int(m.group(1).replace(",", "")), m.group(2), int(m.group(3).replace(",", ""))
            total += cost
            if cycles is None and re.search(r"::update(_masked)? ", what + " "):
                cycles = calls
            elif cycles is None and ("sincos" in what or "ScalarUkf as step::Step>::predict" in what):
                cycles = calls / 5
        if not cycles:
            sys.exit(f"{name}: no update, sincos or floor predict called from criterion's loop")
        return total / cycles / 5
    sys.exit(f"{name}: criterion's loop not found in the profile")


def main():
    names = sys.argv[1:] or ["ekf-analytic", "floor-ekf", "imm", "ukf", "floor-ukf", "sr-ukf"]
    exe = step_executable()
    with tempfile.TemporaryDirectory() as workdir:
        for name in names:
            print(f"{name}: {per_step(exe, name, workdir):.0f} instructions per step")


if __name__ == "__main__":
    main()
