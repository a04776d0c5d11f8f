#!/usr/bin/env bash
# Fails when a module of a lower layer names a module of a higher one (`crate::<module>` in
# code that is not a test). The layer order is stated in src/lib.rs, README.md and
# docs/design/ARCHITECTURE.md ("Layer order as enforced"):
#   geom, solve → rod → linkage → design → import → stages → export → job → main.rs
# Test code (files named tests.rs and `#[cfg(test)] mod … { … }` blocks) may also read
# fixtures through `import`, so it is not checked.
set -euo pipefail
cd "$(dirname "$0")/../src"

rank() {
    case "$1" in
        geom | solve) echo 0 ;;
        rod) echo 1 ;;
        linkage) echo 2 ;;
        design) echo 3 ;;
        import) echo 4 ;;
        stages) echo 5 ;;
        export) echo 6 ;;
        job) echo 7 ;;
        *) echo -1 ;;
    esac
}

layers="geom solve rod linkage design import stages export job"
violations=0
for layer in $layers; do
    own=$(rank "$layer")
    files=$(find "$layer" "$layer.rs" -name '*.rs' -not -name tests.rs 2>/dev/null | sort || true)
    for file in $files; do
        # Print `line:module` for every crate:: path outside comments and test modules.
        refs=$(awk '
            /^#\[cfg\(test\)\]/ { pending = 1; next }
            pending && /^(pub(\([a-z]+\))? )?mod [A-Za-z_0-9]+ *\{/ { skipping = 1; pending = 0; next }
            pending && /^(pub(\([a-z]+\))? )?mod [A-Za-z_0-9]+;/ { pending = 0; next }
            { pending = 0 }
            skipping { if ($0 ~ /^\}/) skipping = 0; next }
            /^[[:space:]]*\/\// { next }
            {
                line = $0
                sub(/\/\/.*/, "", line)
                while (match(line, /crate::[a-z_]+/)) {
                    print FNR ":" substr(line, RSTART + 7, RLENGTH - 7)
                    line = substr(line, RSTART + RLENGTH)
                }
            }' "$file")
        for ref in $refs; do
            module=${ref#*:}
            other=$(rank "$module")
            if [ "$other" -gt "$own" ]; then
                echo "layer violation: src/$file:${ref%%:*}: \`$layer\` (layer $own) uses \`crate::$module\` (layer $other)"
                violations=$((violations + 1))
            fi
        done
    done
done
if [ "$violations" -gt 0 ]; then
    echo "$violations layer violation(s); see the layer order in src/lib.rs"
    exit 1
fi
echo "layers: ok (geom, solve → rod → linkage → design → import → stages → export → job)"
