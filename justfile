# estlab — run `just --list` for the recipes. Everything builds with the one
# release profile, so run, test and bench share their artifacts.

# Run an experiment from experiments/NAME.yaml (extra flags go to estlab)
experiment NAME *ARGS:
    cargo run --release -- experiment {{NAME}} {{ARGS}}

# Tune each estimator's noise scales from NAME's runs (extra flags go to estlab tune)
tune NAME *ARGS:
    cargo run --release -- tune {{NAME}} {{ARGS}}

# Fit the plant's parameters to an experiment's runs or to logs (flags go to estlab identify)
identify +ARGS:
    cargo run --release -- identify {{ARGS}}

# The DFKI rig's five parameters on its three logs jointly (profile intervals), then
# leave-one-out: fitted on two, validated on the third (Wald intervals: the left-out
# log needs the optimum, not the profiles). The UKF's likelihood: the EKF's is rough on
# this rig (docs/tuning.md). Writes reports/identify-dfki*/.
identify-dfki:
    cargo run --release -- identify data/fixtures/dfki/energy_shaping_swingup.csv data/fixtures/dfki/ddp_swingup.csv data/fixtures/dfki/pd_system_identification.csv --params inertia,mass_offset,viscous,coulomb,offset --estimator ukf --name identify-dfki
    cargo run --release -- identify data/fixtures/dfki/ddp_swingup.csv data/fixtures/dfki/pd_system_identification.csv --params inertia,mass_offset,viscous,coulomb,offset --estimator ukf --intervals wald --validate data/fixtures/dfki/energy_shaping_swingup.csv --name identify-dfki-loo-energy
    cargo run --release -- identify data/fixtures/dfki/energy_shaping_swingup.csv data/fixtures/dfki/pd_system_identification.csv --params inertia,mass_offset,viscous,coulomb,offset --estimator ukf --intervals wald --validate data/fixtures/dfki/ddp_swingup.csv --name identify-dfki-loo-ddp
    cargo run --release -- identify data/fixtures/dfki/energy_shaping_swingup.csv data/fixtures/dfki/ddp_swingup.csv --params inertia,mass_offset,viscous,coulomb,offset --estimator ukf --intervals wald --validate data/fixtures/dfki/pd_system_identification.csv --name identify-dfki-loo-pd
    cargo run --release -- identify data/fixtures/dfki/energy_shaping_swingup.csv data/fixtures/dfki/ddp_swingup.csv data/fixtures/dfki/pd_system_identification.csv --plant plants/dfki-pendulum-lag.yaml --params inertia,mass_offset,coulomb,offset,actuator.lag --estimator ukf --intervals wald --name identify-dfki-lag
    python3 tools/dfki_table.py

# Run the whole test suite (the README's test command)
test:
    cargo test --workspace --release

# Run every criterion benchmark (HTML report: target/criterion/report/index.html)
bench:
    cargo bench --workspace

# Run the step benchmark briefly (under 3 minutes)
bench-quick:
    cargo bench --bench step -- --quick

# Save the step benchmark as criterion baseline NAME (compare later with bench-compare)
bench-baseline NAME:
    cargo bench --bench step -- --save-baseline {{NAME}}

# Run the step benchmark against the saved baseline NAME (criterion prints each change)
bench-compare NAME:
    cargo bench --bench step -- --baseline {{NAME}}

# Build the binary with cargo's timing report (target/cargo-timings/cargo-timing.html)
build-timings:
    cargo build --release --timings

# Write reports/bench/README.md from criterion's latest estimates (keeps the sections it has no figures for)
bench-report:
    python3 benches/report.py

# A model file against the built-in pendulum: per filter step (criterion) and the kick's wall time
bench-model-file:
    cargo bench --bench model_file
    cargo build --release
    python3 tools/model_file_wall.py

# The Lorenz-63/96 benchmarks: estlab's cost per observation cycle (criterion), then DAPPER 1.7.1's RMSE and time on SEEDS seeds (in a venv under target/)
bench-lorenz SEEDS="3":
    #!/usr/bin/env bash
    set -euo pipefail
    cargo bench --bench lorenz
    venv="${CARGO_TARGET_DIR:-target}/dapper-venv"
    test -x "$venv/bin/python" || { python3 -m venv "$venv" && "$venv/bin/pip" install -q dapper==1.7.1; }
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 "$venv/bin/python" tools/dapper_lorenz.py {{SEEDS}}

# Measure what recording costs (kick --record all against none) into reports/bench/README.md
bench-recording:
    python3 benches/report.py --recording

# Open the recordings of an experiment in the Rerun viewer
view NAME:
    #!/usr/bin/env bash
    set -euo pipefail
    if ! command -v rerun >/dev/null; then
        echo "The Rerun viewer is not installed. Install the version matching estlab's SDK:"
        echo "    pip install rerun-sdk==0.36.3        (or: cargo install rerun-cli --version 0.36.3 --locked)"
        exit 1
    fi
    shopt -s nullglob
    files=(reports/{{NAME}}/recordings/*.rrd reports/{{NAME}}/summary.rrd)
    if [ ${#files[@]} -eq 0 ]; then
        echo "No recordings in reports/{{NAME}}/: run \`just experiment {{NAME}}\` first."
        exit 1
    fi
    rerun "${files[@]}"

# Render a screenshot of an experiment's first recording into reports/screenshots/NAME.png
screenshot NAME="kick" SCENARIO="kick":
    #!/usr/bin/env bash
    set -euo pipefail
    command -v rerun >/dev/null || { echo "needs the viewer: pip install rerun-sdk==0.36.3"; exit 1; }
    rrd=reports/{{NAME}}/recordings/{{SCENARIO}}_seed2026.rrd
    test -f "$rrd" || cargo run --release -- experiment {{NAME}} --quiet --record first
    mkdir -p reports/screenshots
    # Vulkan through lavapipe (apt install mesa-vulkan-drivers): the GL path has no render context headless.
    # RUST_LOG=error: the viewer shows its own log (software rasteriser, gRPC port, loading) as notices over the panels.
    export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
    RUST_LOG="${RUST_LOG:-error}" WGPU_BACKEND="${WGPU_BACKEND:-vulkan}" rerun --headless --window-size 1400x900 --screenshot-to reports/screenshots/{{NAME}}.png "$rrd"

# Copy the kick's three plots and nonlinearity's paired-ratio plot (SVG and PNG) into reports/figures/
figures:
    #!/usr/bin/env bash
    set -euo pipefail
    test -f reports/kick/rmse_omega_kick.svg || cargo run --release -- experiment kick --quiet --record none
    test -f reports/nonlinearity/paired_rmse_omega.svg || cargo run --release -- experiment nonlinearity --quiet --record none
    mkdir -p reports/figures
    for f in kick/anees_kick kick/omega_error_kick kick/rmse_omega_kick nonlinearity/paired_rmse_omega; do
        cp reports/$f.svg reports/$f.png reports/figures/
    done

# Check that `cargo run` and `cargo test` (release) share every artifact
check-features:
    python3 tools/feature_sets.py

# Compare two runs' outputs (--out roots): runs.parquet bit for bit, tables to 1e-12 (needs pyarrow)
compare OLD NEW EXP="kick":
    python3 tools/compare_outputs.py {{OLD}} {{NEW}} {{EXP}}

# Format and lint (clippy with warnings as errors)
lint:
    cargo fmt --all -- --check
    cargo clippy --workspace --all-targets -- -D warnings

# Write the Slurm scripts for NAME in N shards under OUT (then: bash OUT/slurm/NAME/submit.sh)
plan NAME N OUT=".":
    cargo run --release -- plan {{NAME}} --shards {{N}} --slurm --out {{OUT}}

# Install and start a single-node Slurm on this (Debian) machine, as CI does (root)
slurm-start:
    bash tools/slurm/start.sh
