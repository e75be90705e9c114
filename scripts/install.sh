#!/bin/sh
# Install mjx-cdpr into a virtualenv (what `make install` runs).
#
#   scripts/install.sh              create $VENV if needed, then pip install -e '.[EXTRAS]'
#   scripts/install.sh --dry-run    print the extras it chose and the commands, run nothing
#
# EXTRAS: `test,cuda` (JAX's CUDA 12 build, the `cuda` extra of pyproject.toml) when an NVIDIA driver
# answers (`nvidia-smi -L` lists a GPU: the test train/cli.py's nvidia_gpu_present() makes), else `test`
# (CPU JAX). Set EXTRAS to choose yourself, e.g. EXTRAS=test on a GPU machine for the CPU build.
# Environment: PYTHON (python3), VENV (.venv), EXTRAS (auto).
set -eu

PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
PY="$VENV/bin/python"
DRY_RUN=0
for arg in "$@"; do
    case "$arg" in
        --dry-run) DRY_RUN=1 ;;
        *) echo "scripts/install.sh: unknown argument '$arg' (only --dry-run)" >&2; exit 2 ;;
    esac
done

gpu_present() {
    out=$(nvidia-smi -L 2>/dev/null) || return 1
    case "$out" in
        *GPU*) return 0 ;;
        *) return 1 ;;
    esac
}

if [ -n "${EXTRAS:-}" ]; then
    why="EXTRAS=$EXTRAS given"
elif gpu_present; then
    EXTRAS=test,cuda
    why="nvidia-smi -L lists a GPU: JAX's CUDA 12 build"
else
    EXTRAS=test
    why="no NVIDIA GPU (nvidia-smi -L): CPU JAX"
fi

echo "[install] extras .[$EXTRAS] ($why)"

run() {
    echo "+ $*"
    if [ "$DRY_RUN" = 0 ]; then
        "$@"
    fi
}

if [ ! -x "$PY" ]; then
    run "$PYTHON" -m venv "$VENV"
fi
run "$PY" -m pip install -q --upgrade pip
run "$PY" -m pip install -q -e ".[$EXTRAS]"
