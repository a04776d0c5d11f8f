#!/usr/bin/env bash
# The property tests of every input reader (src/job/pipeline/fuzz_tests.rs) with many more
# cases than the test suite runs, over several seeds: mutated job files, reference linkages,
# C-shell design files, control nets and target meshes must each give one error line naming the
# file, never a panic.
#
#   scripts/fuzz.sh [CASES] [SEEDS...]    default: 2000 cases per property, seeds 1 2 3
#
# A failure prints the seed and the minimal failing case; rerun it with
#   CSHELL_FUZZ_SEED=<seed> CSHELL_FUZZ_CASES=<cases> cargo test --lib fuzz_tests
set -euo pipefail
cd "$(dirname "$0")/.."
cases="${1:-2000}"
shift || true
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(1 2 3)
for seed in "${seeds[@]}"; do
    echo "== seed $seed, $cases cases per property"
    CSHELL_FUZZ_SEED="$seed" CSHELL_FUZZ_CASES="$cases" cargo test --lib --quiet fuzz_tests
done
