#!/bin/sh
# Empty sources for the crates whose manifests are given, so that
# docker/agent.Dockerfile can compile the dependency graph from the
# manifests and the lock alone, in a layer that a change to the project's
# code does not invalidate. Every crate gets an empty src/lib.rs; every
# target a manifest declares ([[bin]], [[test]], [[bench]], [[example]] by
# name) gets a `fn main() {}`, as cargo wants each declared target's file.
set -eu
for manifest in "$@"; do
    dir=$(dirname "$manifest")
    mkdir -p "$dir/src"
    : > "$dir/src/lib.rs"
    awk '
        /^\[\[bin\]\]/ { at = "src/bin/"; next }
        /^\[\[test\]\]/ { at = "tests/"; next }
        /^\[\[bench\]\]/ { at = "benches/"; next }
        /^\[\[example\]\]/ { at = "examples/"; next }
        /^\[/ { at = ""; next }
        at != "" && $1 == "name" { split($0, q, "\""); print at q[2] ".rs"; at = "" }
    ' "$manifest" | while read -r target; do
        mkdir -p "$dir/$(dirname "$target")"
        echo 'fn main() {}' > "$dir/$target"
    done
done
