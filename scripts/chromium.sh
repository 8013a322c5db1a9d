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
if [[ $(id -u) -ne 0 ]] || ! command -v apt-get >/dev/null; then
    echo "chromium.sh: no Chromium found and cannot install one (needs root and apt):" \
        "install Debian's chromium, or set SAVO_CHROMIUM to a Chromium or Chrome binary" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core >/dev/null
command -v chromium
