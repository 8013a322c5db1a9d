#!/usr/bin/env bash
# Python environment for the CleanRL TD3 speed references: scripts/cleanrl_td3.py (PyTorch) and
# scripts/cleanrl_td3_jax.py (JAX/Flax).
#
# Creates a venv at ${SAVO_CLEANRL_VENV:-$HOME/.cache/savo-cleanrl-venv} when absent and installs
# pinned versions into it; a second run with the same pins does nothing, and a venv made with
# other pins (say, before the JAX ones were added) is upgraded in place. Prints the venv's python
# path on stdout as its last line (all progress goes to stderr), so:
#
#     py=$(scripts/cleanrl-venv.sh | tail -n1)
#     OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "$py" scripts/cleanrl_td3.py --total-steps 6000 --learning-starts 1000
#     taskset -c 1 "$py" scripts/cleanrl_td3_jax.py --total-steps 6000 --learning-starts 1000
#
# (Both scripts also default their own one-thread variables: OMP/MKL/OpenBLAS for torch, and
# JAX_PLATFORMS for JAX, set before the library is imported; pin each to one core with
# taskset, as `savo-bench` does.)
#
# Pins: torch 2.5.1 (works with NumPy 1.x and 2.x), gymnasium[mujoco] 1.4.0 with mujoco 3.17.0
# (the MuJoCo build scripts/provision vendors for the Rust side), numpy 2.2.6 (satisfies
# gymnasium's numpy>=1.22 and mujoco's unpinned numpy, and has cp310-cp313 wheels);
# jax 0.4.35 + jaxlib 0.4.35 (jaxlib's PyPI wheel is CPU-only; needs numpy>=1.24, scipy>=1.10,
# Python>=3.10), flax 0.10.2 (the linen API CleanRL's script uses; jax>=0.4.27, numpy>=1.23.2)
# and optax 0.2.4 (jax/jaxlib>=0.4.27, chex>=0.1.87). Their unpinned dependencies (chex,
# orbax-checkpoint, tensorstore, scipy, ml-dtypes, ...) are left to pip, which picks the newest
# releases that still accept jax 0.4.35 and numpy 2.2.6.
#
# torch comes from PyTorch's CPU-only wheel index when that answers within a few seconds (a
# ~200 MB wheel); otherwise from plain PyPI, whose Linux wheel also pulls the CUDA runtime
# packages (a few GB, unused here: the benchmark forces CPU). SAVO_TORCH_INDEX=URL overrides the
# choice; SAVO_TORCH_INDEX=pypi forces plain PyPI. Everything else comes from plain PyPI.
set -euo pipefail

venv=${SAVO_CLEANRL_VENV:-$HOME/.cache/savo-cleanrl-venv}
python=${SAVO_CLEANRL_PYTHON:-python3}
pins=(torch==2.5.1 "gymnasium[mujoco]==1.4.0" mujoco==3.17.0 numpy==2.2.6
  jax==0.4.35 jaxlib==0.4.35 flax==0.10.2 optax==0.2.4)
cpu_index=https://download.pytorch.org/whl/cpu
stamp="$venv/.savo-cleanrl-pins"

if [[ ! -x $venv/bin/python ]]; then
  echo "cleanrl-venv: creating $venv" >&2
  mkdir -p "$(dirname "$venv")"
  "$python" -m venv "$venv"
fi

if [[ -f $stamp && $(cat "$stamp") == "${pins[*]}" ]] \
  && "$venv/bin/python" -c 'import torch, gymnasium, mujoco, numpy, jax, flax, optax' 2>/dev/null; then
  echo "cleanrl-venv: $venv already has ${pins[*]}" >&2
else
  index=${SAVO_TORCH_INDEX:-}
  if [[ -z $index ]]; then
    if "$venv/bin/python" - "$cpu_index/torch/" <<'EOF' 2>/dev/null; then
import sys, urllib.request
urllib.request.urlopen(sys.argv[1], timeout=8).read(1)
EOF
      index=$cpu_index
    else
      index=pypi
    fi
  fi
  "$venv/bin/python" -m pip install -q --upgrade pip >&2
  if [[ $index == pypi ]]; then
    echo "cleanrl-venv: installing torch==2.5.1 from PyPI (CPU-only index unreachable; pulls CUDA packages)" >&2
    "$venv/bin/python" -m pip install torch==2.5.1 numpy==2.2.6 >&2
  else
    echo "cleanrl-venv: installing torch==2.5.1 from $index" >&2
    # --extra-index-url keeps PyPI for torch's own dependencies (sympy, networkx, ...).
    "$venv/bin/python" -m pip install --index-url "$index" --extra-index-url https://pypi.org/simple \
      torch==2.5.1 numpy==2.2.6 >&2
  fi
  # Everything but torch (pins[0]), from PyPI; numpy==2.2.6 is pinned here again so that no
  # JAX dependency can move it.
  "$venv/bin/python" -m pip install "${pins[@]:1}" >&2
  "$venv/bin/python" - >&2 <<'EOF'
import flax, gymnasium, jax, jaxlib, mujoco, numpy, optax, torch
print("cleanrl-venv: torch", torch.__version__, "gymnasium", gymnasium.__version__,
      "mujoco", mujoco.__version__, "numpy", numpy.__version__, "jax", jax.__version__,
      "jaxlib", jaxlib.__version__, "flax", flax.__version__, "optax", optax.__version__,
      "jax devices", jax.devices("cpu"))
EOF
  printf '%s' "${pins[*]}" >"$stamp"
fi

echo "$venv/bin/python"
