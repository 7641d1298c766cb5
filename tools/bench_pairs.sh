#!/usr/bin/env bash
# Interleaved criterion runs of two step benchmarks, for a ratio on a shared,
# noisy machine: OTHER's cycle over BASE's, measured in PAIRS back-to-back
# pairs (each a fresh process: 1 s warm-up, 2 s measurement), printed sorted,
# with their median and the ratio of the two minima.
#   bash tools/bench_pairs.sh imm ekf-analytic 8
#   bash tools/bench_pairs.sh sr-ukf ukf 8
# Builds the step benchmark first (release, the one profile). The short runs
# are not saved as criterion's estimates (--discard-baseline), so a later
# `just bench-report` reads the last full run, not these.
set -euo pipefail
other=${1:?usage: bench_pairs.sh OTHER BASE [PAIRS]}
base=${2:?usage: bench_pairs.sh OTHER BASE [PAIRS]}
pairs=${3:-8}
exe=$(cargo bench --bench step --locked --no-run --message-format=json 2>/dev/null |
    python3 -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "step" and m.get("executable"):
        print(m["executable"])')
mean() {
    "$exe" --bench "^step/$1/cycle\$" --warm-up-time 1 --measurement-time 2 --discard-baseline 2>&1 |
        grep -m1 "time:" | sed 's/.*\[//' |
        awk '{v = $3; if ($4 == "µs") v *= 1e3; if ($4 == "ms") v *= 1e6; if ($4 == "ps") v /= 1e3; print v}'
}
for _ in $(seq "$pairs"); do
    echo "$(mean "$base") $(mean "$other")"
done | python3 -c "
import statistics, sys
p = [tuple(map(float, l.split())) for l in sys.stdin if l.strip()]
r = sorted(b / a for a, b in p)
print('$other / $base per cycle, $pairs interleaved pairs:', ' '.join(f'{x:.2f}' for x in r))
print(f'median {statistics.median(r):.3f}; ratio of minima {min(b for _, b in p) / min(a for a, _ in p):.3f}',
      f'($base {min(a for a, _ in p):.1f} ns, $other {min(b for _, b in p):.1f} ns a cycle of five steps)')
"
