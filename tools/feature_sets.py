#!/usr/bin/env python3
"""Check that `cargo run --release` and `cargo test --release` resolve the same
features for every crate they share (target and host side), so that both use one
set of release artifacts. A difference means switching between them rebuilds
that crate and everything above it (for polars or rerun, many minutes).

    python3 tools/feature_sets.py        # or: just check-features

Exit 0 when the sets agree; 1 with the differing crates listed otherwise. Fix a
difference by naming the crate with the missing features in the root
Cargo.toml's workspace-hack section ([dependencies] for the target side,
[build-dependencies] for build scripts and proc-macros).
"""

import collections
import re
import subprocess
import sys

LINE = re.compile(r"^(\S+ v\S+)(?: \(proc-macro\))?(?: \([^)]*\))? \[(.*)\]$")


def feature_sets(*args):
    out = subprocess.run(
        ["cargo", "tree", "--locked", "-f", "{p} [{f}]", "--prefix", "none", *args],
        capture_output=True, text=True, check=True,
    ).stdout
    sets = collections.defaultdict(set)
    for line in out.splitlines():
        m = LINE.match(line.replace(" (*)", "").strip())
        if m:
            sets[m.group(1)].add(m.group(2))
    return sets


def main():
    test = feature_sets("--workspace", "-e", "normal,build,dev")
    run = feature_sets("-p", "estlab", "-e", "normal,build")
    shared = [p for p in run if p in test]
    differ = [p for p in shared if run[p] != test[p]]
    for p in differ:
        print(f"{p}\n  cargo run:  {sorted(run[p])}\n  cargo test: {sorted(test[p])}")
    print(f"{len(shared)} crates shared by the run and test builds, {len(differ)} with different features")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
