#!/usr/bin/env bash
# The CAD files read by an independent reader: runs the default job (jobs/dome02.toml) with
# `[output] cut_dxf = true` into results/cad-test/ and reads its DXF cut sheets with ezdxf
# (tests/cad/check_dxf.py: units, layers, closed outlines, holes per beam, coordinates equal to
# the SVG sheets' to 1e-6 mm).
#
# Needs Python 3 with venv; installs the pinned ezdxf from PyPI into target/cad-venv when it is
# missing. CSHELL_BATCH names the binary (default target/debug/cshell-batch, which `cargo test`
# builds).
#
# With an argument, checks that results folder instead (no job is run).
set -euo pipefail
cd "$(dirname "$0")/.."

EZDXF_VERSION=1.4.5
venv=target/cad-venv
if ! "$venv/bin/python" -c "import ezdxf, sys; sys.exit(ezdxf.__version__ != '$EZDXF_VERSION')" 2> /dev/null; then
    echo "== installing ezdxf $EZDXF_VERSION into $venv (PyPI)"
    rm -rf "$venv"
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check "ezdxf==$EZDXF_VERSION"
fi

if [ "$#" -gt 0 ]; then
    exec "$venv/bin/python" tests/cad/check_dxf.py "$1"
fi

bin=${CSHELL_BATCH:-target/debug/cshell-batch}
out=results/cad-test
rm -rf "$out"
mkdir -p "$out"
# The default job with its DXF sheets on; its data paths from the repository root.
{
    sed 's|"\.\./tests/data/|"tests/data/|' jobs/dome02.toml
    printf '\n[output]\ncut_dxf = true\n'
} > "$out/dome02.toml"
echo "== the default job with DXF cut sheets → $out/dome02"
RUST_LOG=warn "$bin" run "$out/dome02.toml" --out "$out"
echo "== its DXF files read by ezdxf, against its SVG files"
"$venv/bin/python" tests/cad/check_dxf.py "$out/dome02"
