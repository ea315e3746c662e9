#!/usr/bin/env bash
# Issue 26's device check in two halves.
#   tools/cuda/gpu_check.sh prepare     here: builds the CUDA binary (tools/cuda/build.sh) and puts
#                                       it, compressed, with fixture A into .gpu/ (git-ignored)
#   tools/cuda/gpu_check.sh run OUT     there (the device tool, carry [".gpu"]): unpacks, points
#                                       LD_LIBRARY_PATH at PyTorch's CUDA 13 libraries, runs
#                                       tools/cuda/gpu_check.py into OUT
#   tools/cuda/gpu_check.sh cpu OUT     here: the same stages on the CPU at tiny shapes with the
#                                       CPU binary (the test of the script)
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
SHARED=${STVLA_SHARED:-$ROOT/../shared}
cd "$ROOT"
fixtures() {  # DIR: fixture A from the shared data beside the repository's own fixtures
  mkdir -p "$1"
  cp -r "$SHARED/data/spatialvla_tiny" "$1/"
  for f in paligemma2 paligemma2_io.safetensors zoedepth zoedepth_io.safetensors; do
    cp -r "crates/st-model/tests/fixtures/$f" "$1/"
  done
}
case "${1:?usage: gpu_check.sh prepare|run OUT|cpu OUT}" in
  prepare)
    tools/cuda/build.sh "$ROOT/dist/stvla-cuda"
    rm -rf .gpu && mkdir -p .gpu
    xz -T2 -6 -c dist/stvla-cuda > .gpu/stvla.xz
    fixtures .gpu/fixtures
    du -sh .gpu
    ;;
  run)
    OUT=${2:?OUT}
    xz -dc .gpu/stvla.xz > /tmp/stvla && chmod +x /tmp/stvla
    LIB=$(python3 -c 'import nvidia, os; print(os.path.join(nvidia.__path__[0], "cu13", "lib"))')
    export LD_LIBRARY_PATH="$LIB${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
    nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
    PYTHONUNBUFFERED=1 python3 tools/cuda/gpu_check.py --bin /tmp/stvla --fixtures .gpu/fixtures \
      --out "$OUT" --device cuda
    ;;
  cpu)
    OUT=${2:?OUT}
    T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
    fixtures "$T/fixtures"
    PY=${PYTHON:-python3}
    "$PY" tools/cuda/gpu_check.py --bin "${STVLA:-${CARGO_TARGET_DIR:-$ROOT/target}/release/stvla}" \
      --fixtures "$T/fixtures" --out "$OUT" --device cpu --quick --half f16 --steps 3
    ;;
  *) echo "gpu_check.sh: unknown step $1 (prepare, run OUT or cpu OUT)" >&2; exit 2 ;;
esac
