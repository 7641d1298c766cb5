#!/usr/bin/env python3
"""The kick on plants/pendulum.yaml against the built-in pendulum, in wall time.

Runs `estlab experiment kick --record none` and the same experiment with
`plant: { file: plants/pendulum.yaml }`, alternating, REPEATS times each, and
prints the medians and their ratio (#26's budget: at most 1.5×). Build first
(`cargo build --release`); the binary is taken from $CARGO_TARGET_DIR or target/.
"""
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPEATS = 7
ROOT = Path(__file__).resolve().parent.parent


def main():
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    exe = target / "release" / "estlab"
    if not exe.exists():
        sys.exit(f"{exe} not found: run `cargo build --release` first")
    kick = (ROOT / "experiments" / "kick.yaml").read_text()
    plant = ROOT / "plants" / "pendulum.yaml"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        builtin = tmp / "kick.yaml"
        builtin.write_text(kick)
        model = tmp / "kick-file.yaml"
        model.write_text(kick.replace("runs: 100", f"runs: 100\nplant: {{ file: {plant} }}", 1))
        times = {"built-in": [], "model file": []}
        for _ in range(REPEATS):
            for name, path in [("built-in", builtin), ("model file", model)]:
                start = time.perf_counter()
                subprocess.run(
                    [str(exe), "experiment", str(path), "--record", "none", "--quiet", "--out", str(tmp / "out")],
                    check=True,
                    stdout=subprocess.DEVNULL,
                )
                times[name].append(time.perf_counter() - start)
    b, m = statistics.median(times["built-in"]), statistics.median(times["model file"])
    print(f"kick, --record none, median of {REPEATS}: built-in {b:.3f} s, model file {m:.3f} s, ratio {m / b:.2f}")


if __name__ == "__main__":
    main()
