#!/usr/bin/env bash
# Prints the path of a headless-capable Chromium for tests/browser.rs, installing Debian's
# `chromium` package (as root, through apt) when none is found. SAVO_CHROMIUM names one to use.
set -euo pipefail
for candidate in "${SAVO_CHROMIUM:-}" chromium chromium-browser google-chrome; do
    [[ -n $candidate ]] || continue
    if path=$(command -v "$candidate"); then
        echo "$path"
        exit 0
    fi
done
"$(dirname "$0")/debian-install.sh" chromium.sh \
    "install Debian's chromium, or set SAVO_CHROMIUM to a Chromium or Chrome binary" \
    chromium fonts-dejavu-core
command -v chromium
