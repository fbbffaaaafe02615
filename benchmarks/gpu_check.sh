#!/usr/bin/env bash
# The GPU path in one command: EGL renderer, post-processing on CUDA against
# the CPU, training throughput fed from memory and on the fly (see the
# docstring of benchmarks/gpu_check.py). Under ten minutes on one H100.
#
#   bash benchmarks/gpu_check.sh            # full sizes
#   bash benchmarks/gpu_check.sh --quick    # tiny sizes, CPU-only machines
#
# Extra arguments go to gpu_check.py. Output is also written to
# benchmarks/results/gpu_check[_quick].log, the results to gpu_check*.json.
set -uo pipefail
cd "$(dirname "$0")/.."

export PYOPENGL_PLATFORM=egl
# One thread per process for OpenMP/BLAS: 15 loader workers share 16 cores;
# gpu_check.py gives the main process every core through torch.set_num_threads.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
export MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"

# Where the NVIDIA driver is mounted under /usr/local/nvidia (containers), glvnd needs its EGL vendor file.
nv_egl=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
if [ -z "${__EGL_VENDOR_LIBRARY_FILENAMES:-}" ] && [ -f "$nv_egl" ]; then
    export __EGL_VENDOR_LIBRARY_FILENAMES="$nv_egl"
fi

if [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi

args=("$@")
log=benchmarks/results/gpu_check.log
case " $* " in *" --quick "*) log=benchmarks/results/gpu_check_quick.log ;; esac
mkdir -p benchmarks/results

{
    echo "gpu_check $(date -u +%Y-%m-%dT%H:%M:%SZ) on $(hostname), python: $PY"
    if command -v nvidia-smi >/dev/null 2>&1; then
        nvidia-smi -L
        args=(--require-nvidia "${args[@]}")
    else
        echo "nvidia-smi: not found (no NVIDIA driver on this machine)"
    fi
    # 590 s: a hung check (e.g. a driver stall) still ends the run inside ten minutes.
    timeout -k 10 590 "$PY" benchmarks/gpu_check.py "${args[@]}"
    rc=$?
    echo "gpu_check.py exit status $rc"
    exit $rc
} 2>&1 | tee "$log"
exit "${PIPESTATUS[0]}"
