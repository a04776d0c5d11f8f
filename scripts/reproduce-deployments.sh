#!/usr/bin/env bash
# Reproduces the reference deployments of VALIDATION.md §6 (dome02, shell02, flower01 pinned;
# torus_symmetric attracted) in a release build, three runs each, and prints one Markdown table
# row per model: joint deviation (max, RMS, % of the stored deployed joint bbox diagonal),
# elastic energy and its relative difference to the stored state, Newton iterations (ours, max
# per step, reference), median deployment wall time, reference time and the speed-up; then
# the Newton iterations of every continuation step (ours and the reference's).
set -euo pipefail
cd "$(dirname "$0")/.."
echo "| model | mode | joints max % | joints RMS % | elastic energy | rel. diff | Newton its (max/step) | ref. its | time (s) | ref. time (s) | speed-up |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
status=0
out=$(cargo test --release --quiet --test reference_deployments -- --ignored --nocapture --test-threads 1 "$@" 2>&1) || status=$?
grep -oE '\| [a-z0-9_]+ \| (pinned|attracted) .*\|$' <<<"$out" || true
echo
grep -oE 'iterations per step.*' <<<"$out" || true
if [ "$status" -ne 0 ]; then
  grep -E 'panicked|FAILED' <<<"$out" || true
fi
exit "$status"
