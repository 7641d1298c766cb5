#!/usr/bin/env python3
"""Compare the outputs of two runs of one experiment, as a refactor must keep them.

    python3 tools/compare_outputs.py OLD_ROOT NEW_ROOT EXPERIMENT

OLD_ROOT and NEW_ROOT are the `--out` folders of the two runs. Checks:
- data/<exp>/runs.parquet: the same columns in the same order with the same
  types, and every value equal (nulls in the same places, floats bit for bit);
- data/<exp>/metrics.parquet, data/<exp>/consistency.parquet,
  reports/<exp>/summary.csv, reports/<exp>/paired.csv: the same columns and rows,
  every number equal to <= 1e-12 relative, every other value equal.
Prints what differs and exits 1 if anything does. Needs pyarrow.
"""
import csv
import math
import struct
import sys

import pyarrow.parquet as pq

REL = 1e-12


def close(a, b):
    if a is None or b is None:
        return a is b
    if isinstance(a, float) or isinstance(b, float):
        a, b = float(a), float(b)
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return abs(a - b) <= REL * max(abs(a), abs(b)) or a == b
    return a == b


def bits(v):
    return None if v is None else struct.pack("<d", v) if isinstance(v, float) else v


def parquet(old, new, exact):
    a, b = pq.read_table(old), pq.read_table(new)
    problems = []
    if a.schema.names != b.schema.names:
        problems.append(f"columns differ:\n  old {a.schema.names}\n  new {b.schema.names}")
        return problems
    for name in a.schema.names:
        ta, tb = a.schema.field(name).type, b.schema.field(name).type
        if ta != tb:
            problems.append(f"{name}: type {ta} vs {tb}")
    if a.num_rows != b.num_rows:
        problems.append(f"rows: {a.num_rows} vs {b.num_rows}")
        return problems
    for name in a.schema.names:
        ca, cb = a.column(name).to_pylist(), b.column(name).to_pylist()
        same = (lambda x, y: bits(x) == bits(y)) if exact else close
        bad = [i for i, (x, y) in enumerate(zip(ca, cb)) if not same(x, y)]
        if bad:
            i = bad[0]
            problems.append(f"{name}: {len(bad)} rows differ, first at row {i}: {ca[i]!r} vs {cb[i]!r}")
    return problems


def table_csv(old, new):
    with open(old) as f:
        a = list(csv.reader(f))
    with open(new) as f:
        b = list(csv.reader(f))
    problems = []
    if a[0] != b[0]:
        return [f"header differs:\n  old {a[0]}\n  new {b[0]}"]
    if len(a) != len(b):
        return [f"rows: {len(a) - 1} vs {len(b) - 1}"]

    def value(s):
        try:
            return float(s)
        except ValueError:
            return s if s != "" else None

    for r, (ra, rb) in enumerate(zip(a[1:], b[1:]), start=1):
        for h, x, y in zip(a[0], ra, rb):
            if not close(value(x), value(y)):
                problems.append(f"row {r} {h}: {x} vs {y}")
    return problems


def main():
    if len(sys.argv) != 4:
        print(__doc__.strip())
        return 2
    old, new, exp = sys.argv[1:]
    checks = [
        (f"data/{exp}/runs.parquet", lambda a, b: parquet(a, b, exact=True)),
        (f"data/{exp}/metrics.parquet", lambda a, b: parquet(a, b, exact=False)),
        (f"data/{exp}/consistency.parquet", lambda a, b: parquet(a, b, exact=False)),
        (f"reports/{exp}/summary.csv", table_csv),
        (f"reports/{exp}/paired.csv", table_csv),
    ]
    failed = False
    for rel, check in checks:
        problems = check(f"{old}/{rel}", f"{new}/{rel}")
        print(f"{rel}: {'equal' if not problems else 'DIFFERS'}")
        for p in problems[:20]:
            print(f"  {p}")
        failed |= bool(problems)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
