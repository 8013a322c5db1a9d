#!/usr/bin/env bash
# Prints the path of mdbook 0.5.4 for tests/docs.rs and `mdbook build docs`, building it from
# crates.io (without its server and watcher) into a cache outside the clone when absent, so a
# fresh clone (CI) reuses it. SAVO_MDBOOK names one to use.
set -euo pipefail
version=0.5.4
if [[ -n ${SAVO_MDBOOK:-} ]]; then
    echo "$SAVO_MDBOOK"
    exit 0
fi
root=${SAVO_TOOLS:-${XDG_CACHE_HOME:-${HOME:-/tmp}/.cache}/savo/tools}
bin="$root/bin/mdbook"
if [[ -x $bin ]] && [[ $("$bin" --version 2>/dev/null) == "mdbook v$version" ]]; then
    echo "$bin"
    exit 0
fi
echo "mdbook.sh: building mdbook $version into $root (a few minutes, once)" >&2
# Its own target folder: the tools' build never touches the project's.
CARGO_TARGET_DIR="$root/target" cargo install mdbook --version "$version" --locked \
    --no-default-features --features search --root "$root" --quiet >&2
rm -rf "$root/target"
echo "$bin"
