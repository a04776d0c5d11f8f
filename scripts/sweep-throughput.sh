#!/usr/bin/env bash
# Throughput of a 100-variant deployment sweep of dome02 run locally, two jobs at a time: jobs
# per minute, and where each job's time goes (its deployment versus everything else the
# runner does for it: expanding and validating the sweep, reading the linkage, building the
# layout, writing results), with the process start and the batch set-up counted too.
#
#   scripts/sweep-throughput.sh [VARIANTS] [JOBS_AT_ONCE]     (defaults 100, 2)
#   LEAN=1 scripts/sweep-throughput.sh    the variants write their records only (no meshes,
#                                          plots or report: the [output] switches)
#
# Builds and uses target/release/cshell-batch, and python3 for the statistics.
# Results: docs/validation.md, "Sweeps and Slurm".
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
N=${1:-100}
JOBS=${2:-2}
BIN=$ROOT/target/release/cshell-batch
cargo build --release --quiet
TMP=$(mktemp -d /tmp/cshell-throughput.XXXXXX)
trap 'rm -rf "$TMP"' EXIT

# N target angles from 1.06 rad in steps of 0.003 (up to dome02's stored 1.3604 for N = 100).
angles=$(python3 -c "print(', '.join(f'{1.06 + 0.003 * i:.3f}' for i in range($N)))")
cat >"$TMP/sweep.toml" <<EOF
name = "dome02-throughput"
[layout]
source = "reference"
path = "$ROOT/tests/data/dome02/flat_initial.json.gz"
[deploy]
target_angle = 1.36
steps = 30
rigid = "pin-central-joint"
grad_tol = 1e-5
[sweep]
"deploy.target_angle" = [$angles]
EOF
if [ -n "${LEAN:-}" ]; then
    printf '[output]\nmeshes = false\nplots = false\nreport = false\n' >>"$TMP/sweep.toml"
fi

start=$(date +%s%N)
if ! "$BIN" run "$TMP/sweep.toml" --out "$TMP/results" --jobs "$JOBS" >"$TMP/run.log" 2>&1; then
    tail -20 "$TMP/run.log" >&2
    echo "sweep-throughput: the sweep failed" >&2
    exit 1
fi
total_ms=$((($(date +%s%N) - start) / 1000000))

python3 - "$TMP/results" "$total_ms" "$JOBS" <<'EOF'
import json, os, statistics, sys
root, total_ms, jobs = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rows = []
for d, _, files in os.walk(root):
    if "metrics.json" in files:
        m = json.load(open(os.path.join(d, "metrics.json")))
        stages = {k: v["wall_time_s"] for k, v in m["stages"].items()}
        rows.append((m["wall_time_s"], stages))
n = len(rows)
total = total_ms / 1000
job_s = [w for w, _ in rows]
deploy_s = [s.get("deploy", 0.0) for _, s in rows]
# Everything a job does besides deploying, and the batch's share beyond the jobs themselves
# (process start, expanding and validating the sweep, scheduling) spread over its jobs.
inside = [w - d for w, d in zip(job_s, deploy_s)]
batch = max(total - sum(job_s) / jobs, 0.0)
per_job_overhead = [i + batch * jobs / n for i in inside]
share = [o / w for o, w in zip(per_job_overhead, job_s)]
stage_names = sorted({k for _, s in rows for k in s})
print(f"variants                      {n}")
print(f"jobs at once                  {jobs}")
print(f"wall time                     {total:.1f} s")
print(f"jobs per minute               {60 * n / total:.1f}")
print(f"job time, median              {statistics.median(job_s):.3f} s")
print(f"deploy stage, median          {statistics.median(deploy_s):.3f} s")
print(f"batch set-up and start        {batch:.2f} s in all")
print(f"overhead per job, median      {statistics.median(per_job_overhead) * 1000:.0f} ms")
print(f"overhead share, median (max)  {100 * statistics.median(share):.1f} % ({100 * max(share):.1f} %)")
print("stage medians (s):", ", ".join(f"{k} {statistics.median([s.get(k, 0.0) for _, s in rows]):.3f}" for k in stage_names))
EOF
