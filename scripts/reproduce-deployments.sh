#!/usr/bin/env bash
# Reproduces the reference deployments of VALIDATION.md §6 (dome02, shell02, flower01 pinned;
# torus_symmetric attracted) in a release build, three runs each, and prints:
#   1. one Markdown row per model: joint deviation from the stored deployed state (max, RMS, % of
#      its joint bbox diagonal), elastic energy and its relative difference to the stored state,
#      Newton iterations (ours, max per step, reference), our median continuation wall time,
#      the reference solver's time re-measured on this host kind
#      (tests/data/peer_runs/timings-same-host.json) and the speed-up;
#   2. the Newton iterations of every continuation step, ours and the reference's;
#   3. where our time goes: milliseconds per Newton iteration of each phase of the last run
#      (source-frame updates, energy/gradient/Hessian evaluation, assembly, factorisation,
#      triangular solves, line search, norm estimates + symbolic analysis, prediction, state
#      saves, the rest), then the set-up and the flat pre-solve in ms;
#   4. the checks: a one-thread run bit-identical to the two-thread ones, the joints and energies
#      against the recorded baseline (tests/data/deploy_baseline, 1e-9 relative), and how far the
#      state is from the exact equilibrium (a solve to 1e-11 from it, pinned models).
# Arguments are passed to the test binary (e.g. a model name to run one).
set -euo pipefail
cd "$(dirname "$0")/.."
status=0
out=$(cargo test --release --quiet --test reference_deployments -- --ignored --nocapture --test-threads 1 "$@" 2>&1) || status=$?
echo "| model | mode | joints max % | joints RMS % | elastic energy | rel. diff | Newton its (max/step) | ref. its | time (s) | ref. time (s) | speed-up |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
grep -oE '^\| [a-z0-9_]+ \| (pinned|attracted) .*\|$' <<<"$out" || true
echo
grep -oE 'iterations per step.*' <<<"$out" || true
echo
echo "| model | Newton its | ms/it | frames | evaluation | assembly | factorisation | solve | line search | norm est. + symbolic | prediction | state saves | other | set-up ms | pre-solve ms |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
grep -oE '^\| [a-z0-9_]+ \| [0-9]+ \| .*\|$' <<<"$out" || true
echo
# Not anchored: the test binary prints a progress dot before a test's first line.
grep -oE '(reference host|baseline [a-z0-9_]+:|[a-z0-9_]+: (one thread|final)).*' <<<"$out" | awk '!seen[$0]++' || true
if [ "$status" -ne 0 ]; then
  grep -E 'panicked|FAILED' <<<"$out" || true
fi
exit "$status"
