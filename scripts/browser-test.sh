#!/usr/bin/env bash
# The report in a real browser: runs the default job (jobs/dome02.toml) into
# results/browser-test/, checks its .glb files with the Khronos glTF validator (counts against
# the PLY files, attribute names) and opens its report.html from disk in headless Chromium
# (no console errors, every reference resolves, the 3D view draws in every colour mode), and
# writes the screenshot beside it (results/browser-test/dome02/report.png).
#
# Needs Node.js >= 20 with npm. Installs what is missing: Debian's chromium (needs root and
# Debian's package registry) and the pinned npm packages of tests/browser (playwright-core,
# gltf-validator; npm registry). CSHELL_BATCH names the binary (default
# target/debug/cshell-batch, which `cargo test` builds); CHROMIUM the browser (default: the
# chromium on PATH).
#
# With arguments, checks those reports instead (no job is run), e.g. every report of a batch:
#   bash scripts/browser-test.sh results/dome02-angles/*/report.html
set -euo pipefail
cd "$(dirname "$0")/.."

if [ -z "${CHROMIUM:-}" ] && ! command -v chromium > /dev/null; then
    echo "== installing Debian's chromium"
    apt-get update -q > /dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium > /dev/null
fi
export CHROMIUM=${CHROMIUM:-$(command -v chromium)}
# playwright-core 1.66 needs Node.js 20 or newer (Debian 12's own nodejs is 18).
node_major=$(node -p 'process.versions.node.split(".")[0]' 2> /dev/null || echo 0)
if [ "$node_major" -lt 20 ] || ! command -v npm > /dev/null; then
    echo "the browser test needs Node.js >= 20 with npm (found: $(node --version 2> /dev/null || echo none))" >&2
    exit 1
fi
if [ ! -d tests/browser/node_modules/playwright-core ] || [ ! -d tests/browser/node_modules/gltf-validator ]; then
    echo "== npm ci (tests/browser: playwright-core, gltf-validator)"
    (cd tests/browser && npm ci --no-audit --no-fund --loglevel=error)
fi

if [ "$#" -gt 0 ]; then
    exec node tests/browser/check-report.mjs "$@"
fi

bin=${CSHELL_BATCH:-target/debug/cshell-batch}
out=results/browser-test
rm -rf "$out"
echo "== the default job (jobs/dome02.toml) → $out/dome02"
RUST_LOG=warn "$bin" run jobs/dome02.toml --out "$out"
echo "== the .glb files in the Khronos glTF validator"
node tests/browser/check-glb.mjs "$out/dome02"
echo "== report.html in headless Chromium"
node tests/browser/check-report.mjs --require-viewer "$out/dome02/report.html"
