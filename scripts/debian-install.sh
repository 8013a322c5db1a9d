#!/usr/bin/env bash
# Installs Debian packages that a test needs (as root, through apt), or says why it cannot and
# what to do instead:  scripts/debian-install.sh WHO INSTEAD PACKAGE...
set -euo pipefail
who=$1 instead=$2
shift 2
if [[ $(id -u) -ne 0 ]] || ! command -v apt-get >/dev/null; then
    echo "$who: cannot install $* (needs root and apt): $instead" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "$@" >/dev/null
