#!/usr/bin/env bash
# The paper's Table 1 reproduced: runs every row we build (scripts/table1/rows.toml names them:
# jobs/paper/, jobs/inverse/saddle-*.toml and the default job) and writes the table with our
# row above the paper's for each model, the optimisation times against the paper's, and the
# paper's statements checked on our numbers.
#
#   scripts/reproduce-table.sh            full settings, release build: results/table1/ and
#                                         docs/table1.md
#   scripts/reproduce-table.sh --quick    every optimisation capped at QUICK_ITERATIONS (default
#                                         10) outer iterations and the planarisation at 300:
#                                         results/table1-quick/ and results/table1-quick.md, then
#                                         the figures checked against the bands recorded in
#                                         scripts/table1/quick-recorded.toml (CI runs this)
#   --record                              (with --quick) record the run's figures as the new
#                                         reference instead of checking them
#
# Environment: CSHELL_BATCH (the binary; default: a release build, or with --quick the dev
# build of `cargo test`), OUT (the results folder), JOBS (jobs at a time, default 2).
set -euo pipefail
cd "$(dirname "$0")/.."

mode=full
record=0
for arg in "$@"; do
    case "$arg" in
        --quick) mode=quick ;;
        --record) record=1 ;;
        *)
            echo "usage: scripts/reproduce-table.sh [--quick [--record]]" >&2
            exit 2
            ;;
    esac
done
if [[ $record == 1 && $mode != quick ]]; then
    echo "--record goes with --quick (the full run's figures are the table itself)" >&2
    exit 2
fi

jobs_files=(
    jobs/dome02.toml
    jobs/paper/three-bumps.toml
    jobs/paper/torus-optimise.toml
    jobs/paper/double-bumps-sections.toml
    jobs/inverse/saddle-square.toml
    jobs/inverse/saddle-rhombus.toml
)
rows=scripts/table1/rows.toml
recorded=scripts/table1/quick-recorded.toml

if [[ $mode == full ]]; then
    if [[ -z ${CSHELL_BATCH:-} ]]; then
        cargo build --release --quiet
        CSHELL_BATCH=target/release/cshell-batch
    fi
    out="${OUT:-results/table1}"
    markdown=docs/table1.md
    settings=()
    command="scripts/reproduce-table.sh (${JOBS:-2} jobs at a time)"
else
    if [[ -z ${CSHELL_BATCH:-} ]]; then
        cargo build --quiet
        CSHELL_BATCH=target/debug/cshell-batch
    fi
    out="${OUT:-results/table1-quick}"
    markdown="$out.md"
    iterations="${QUICK_ITERATIONS:-10}"
    settings=(--set "optimise.max_iterations=$iterations" --set flatten.max_iterations=300 --set optimise.free_opening=false)
    command="scripts/reproduce-table.sh --quick (${JOBS:-2} jobs at a time; optimise.max_iterations = $iterations, flatten.max_iterations = 300, no free opening)"
fi

start=$(date +%s)
# The batch goes on past a failing job; the table then shows its row as failed (its older
# results are not used) and the band check fails on it.
status=0
"$CSHELL_BATCH" run "${jobs_files[@]}" --out "$out" --jobs "${JOBS:-2}" --force ${settings[@]+"${settings[@]}"} || status=$?
echo "== the rows ran in $(($(date +%s) - start)) s (exit status $status)"

table_args=(--rows "$rows" --mode "$mode" --command "$command" --markdown "$markdown")
if [[ $mode == quick && $record == 1 ]]; then
    table_args+=(--record "$recorded")
elif [[ $mode == quick ]]; then
    table_args+=(--check "$recorded")
fi
"$CSHELL_BATCH" paper-table "$out" "${table_args[@]}"
echo "== wrote $markdown"
exit "$status"
