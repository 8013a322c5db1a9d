#!/usr/bin/env bash
# Makes sure a Vulkan driver is present for tests/gpu.rs (the `wgpu` backend): a machine
# without a GPU gets Debian's `mesa-vulkan-drivers`, whose lavapipe runs Vulkan on the CPU.
# lavapipe speaks for correctness only, not for speed.
set -euo pipefail
shopt -s nullglob
icds=(/usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json)
if ((${#icds[@]} > 0)); then
    exit 0
fi
"$(dirname "$0")/debian-install.sh" vulkan.sh \
    "install Debian's mesa-vulkan-drivers, or a GPU's Vulkan driver" mesa-vulkan-drivers
