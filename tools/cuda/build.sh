#!/usr/bin/env bash
# Builds `stvla` with CUDA (`--features cuda`) on a machine with or without a GPU, strips it, and
# copies it to OUT (default dist/stvla-cuda) so that it can travel to a GPU machine:
#   tools/cuda/build.sh [OUT]
# The CUDA 13.0 toolkit comes from NVIDIA's PyPI wheels (tools/cuda/toolkit.sh, into
# .cuda-toolkit, ~1.2 GB) unless CUDA_HOME names one with bin/nvcc. CUDA_COMPUTE_CAP picks the
# GPU generation the kernels are compiled for (default 90: H100/H200). On the GPU machine the
# binary needs CUDA 13's cublas, curand, nvrtc and cudart on LD_LIBRARY_PATH (PyTorch's
# nvidia/cu13/lib has them) and the driver's libcuda.so.1.
# CHECK=1 only type-checks (`cargo check --features cuda`, what CI runs), nothing is linked.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
OUT=${1:-$ROOT/dist/stvla-cuda}
cd "$ROOT"
if [ -z "${CUDA_HOME:-}" ] || [ ! -x "$CUDA_HOME/bin/nvcc" ]; then
  TK="$ROOT/.cuda-toolkit"
  [ -f "$TK/env.sh" ] || { cargo fetch -q; tools/cuda/toolkit.sh "$TK"; }
  # shellcheck disable=SC1091
  source "$TK/env.sh"
fi
export CUDA_COMPUTE_CAP=${CUDA_COMPUTE_CAP:-90}
if [ "${CHECK:-0}" = 1 ]; then
  exec cargo check --profile release-cuda -p stvla --features cuda
fi
cargo build --profile release-cuda -p stvla --features cuda
BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release-cuda/stvla"
mkdir -p "$(dirname "$OUT")"
strip -o "$OUT.tmp" "$BIN" && mv "$OUT.tmp" "$OUT"
echo "$OUT: $(du -h "$OUT" | cut -f1), $("$OUT" --version 2>/dev/null || echo 'runs where the CUDA libraries are')"
