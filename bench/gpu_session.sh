#!/usr/bin/env bash
# The steps of one GPU lease (the device tool's machine), one per call; figures go to $OUT as they come.
#   1. carry .gpu/site.part.aa:                       bash bench/gpu_session.sh stage
#      (also measures the bf16 matmul rate, which needs only the image's JAX); a bundle in more parts than
#      fit one call beside the tree (64 MiB): at once, carry .gpu/site.part.ab: MATMUL=0 bash bench/gpu_session.sh stage
#   2. at once, carry the last part and .gl:          bash bench/gpu_session.sh bench
#   3. on the warm machine:                           bash bench/gpu_session.sh recipe [max_seconds]
#   4. on the warm machine:                           bash bench/gpu_session.sh all [max_seconds]
#      or any configs in order, each continuing from the one before: bash bench/gpu_session.sh run SECONDS gpu ...
#   5. a second stage from runs trained elsewhere (copied under .gpu/init/, carried): the stage, then Table 1 of
#      each pair on the test scenes:     bash bench/gpu_session.sh from SECONDS CONFIG RUN_NAME ...
#   6. runs side by side, each a NAME=CONFIG [ARG...] word:  bash bench/gpu_session.sh side SECONDS SPEC...
#   7. the bare training command (make train's: both stages, Table 1, Figure 1), with overrides for both stages:
#                                                      bash bench/gpu_session.sh bare SECONDS [key=value ...]
#   8. Table 1 of two runs in /tmp/runs:  bash bench/gpu_session.sh table SECONDS PPO_NAME GRPO_NAME
# Extra overrides per config: ARGS_gpu="num_updates=30" ARGS_gpu_grpo="..." (names with _ for -).
# .gpu/ comes from ../shared/tools/gpu-bundle.sh (site.part.aa, .ab, ...: one transfer each); .gl holds the EGL
# loader debs (device README).
# Runs live in /tmp/runs on the machine, so a stopped recipe resumes there in the next call.
set -uo pipefail
step=${1:?stage|bench|recipe|all|run|from|seeds|side|bare|table}
limit=${2:-560}
shift $(( $# < 2 ? $# : 2 ))
out=${OUT:-/tmp/out}
mkdir -p "$out"

setup() {
  if [ ! -d /tmp/site ]; then
    mkdir -p /tmp/stage && cp .gpu/site.part.* /tmp/stage/ 2>/dev/null
    cat /tmp/stage/site.part.* | xz -d -T0 | tar x -C /tmp || exit 3
    # The image's own flax is built for its newer jax (0.11 renamed the hijax API flax 0.12.8 uses).
    if python3 -c "import flax" 2>/dev/null; then rm -rf /tmp/site/flax /tmp/site/flax-*.dist-info; fi
  fi
  for f in .gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
  export PYTHONPATH=/tmp/site:$PWD MUJOCO_GL=egl XLA_PYTHON_CLIENT_PREALLOCATE=false PYTHONUNBUFFERED=1
  export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=2
}

pack_run() {  # what a run leaves worth keeping, without the optimiser state: $1 run dir, $2 archive
  local run=$1
  (cd "$(dirname "$run")" && tar cJf "$2" --exclude='train_state' --exclude='tensorboard' \
      "$(basename "$run")/config.json" "$(basename "$run")/metrics.jsonl" "$(basename "$run")/eval" \
      "$(basename "$run")/checkpoints/best" 2>/dev/null || true)
}

table1() {  # Table 1 of PPO run $1, GRPO run $2 (within $limit s) -> $out/table1_$3.md/.json, printout to $out/$4
  timeout "$limit" python3 -m train.cli.eval --table "$1" "$2" --out "/tmp/tables/$3" 2>&1 | tail -40 | tee -a "$out/$4"
  [ -f "/tmp/tables/$3/table1.md" ] && cp "/tmp/tables/$3/table1.md" "$out/table1_$3.md" \
    && cp "/tmp/tables/$3/table1.json" "$out/table1_$3.json"
}

case $step in
  stage)
    mkdir -p /tmp/stage && cp .gpu/site.part.* /tmp/stage/
    nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm,clocks.max.sm --format=csv | tee "$out/gpu.txt"
    python3 -c 'import jax; print(jax.__version__, jax.devices())' | tee -a "$out/gpu.txt"
    # The matmul part needs only the image's JAX: the card's bf16 rate, the denominator of MFU (MATMUL=0 skips it).
    [ "${MATMUL:-1}" = 0 ] || python3 -c "from pathlib import Path; from train.bench.results import Results; \
from train.bench.common import default_sizes; from train.bench.matmul import bench_matmul; \
r = Results(Path('$out'), 'gpu', 'matmul'); bench_matmul(r, default_sizes(True)); r.finalize()" 2>&1 | tail -3
    ;;
  bench)
    setup
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
    git log -1 --format=%H 2>/dev/null | tee -a "$out/gpu.txt"
    parts=${BENCH_PARTS:-matmul,baseline,iteration}
    configs=${BENCH_CONFIGS:-bench/configs/gpu-2026-12-13.yaml,gpu,gpu_grpo}
    python3 -m train.cli.bench --parts "$parts" --iteration-configs "$configs" --image-sizes 64 --out "$out" \
      --tag "${BENCH_TAG:-iteration}" \
      2>&1 | grep -v "Warp CUDA\|absl" | tee "$out/bench.log"
    tar cJf "$out/warp-cache.tar.xz" -C /root/.cache warp 2>/dev/null
    ;;
  recipe|all|run)
    setup
    case $step in recipe) plan=(gpu gpu_grpo) ;; all) plan=(gpu_all) ;; run) plan=("$@") ;; esac
    prev=""
    for name in "${plan[@]}"; do
      extra=()
      [ -n "$prev" ] && extra=(--init-from "/tmp/runs/$prev")
      var="ARGS_${name//-/_}"
      read -r -a more <<< "${!var:-}"
      extra+=("${more[@]}")
      start=$(date +%s)
      timeout "$limit" python3 -m train.cli.train "$name" "out_dir=/tmp/runs/$name" log.progress=false "${extra[@]}" \
        2>&1 | grep -v "Warp CUDA\|absl\|read only" | tee -a "$out/$step.log"
      echo "[gpu_session] $name: $(( $(date +%s) - start )) s wall" | tee -a "$out/$step.log"
      limit=$(( limit - ($(date +%s) - start) ))
      pack_run "/tmp/runs/$name" "$out/$name.tar.xz"
      prev=$name
      [ "$limit" -le 30 ] && break
    done
    [ -f "$out/warp-cache.tar.xz" ] || tar cJf "$out/warp-cache.tar.xz" -C /root/.cache warp 2>/dev/null
    ;;
  from)
    setup
    config=${1:?from SECONDS CONFIG RUN_NAME ...}
    shift
    mkdir -p /tmp/init
    [ -d .gpu/init ] && cp -r .gpu/init/. /tmp/init/
    for name in "$@"; do
      [ -d "/tmp/init/$name" ] || { echo "[gpu_session] no /tmp/init/$name (carry .gpu/init/$name)"; continue; }
      run=/tmp/runs/${config}_$name
      start=$(date +%s)
      timeout "$limit" python3 -m train.cli.train "$config" --init-from "/tmp/init/$name" "out_dir=$run" \
        log.progress=false 2>&1 | grep -v "Warp CUDA\|absl\|read only" | tee -a "$out/from.log"
      table1 "/tmp/init/$name" "$run" "$name" from.log
      echo "[gpu_session] $config from $name: $(( $(date +%s) - start )) s wall" | tee -a "$out/from.log"
      limit=$(( limit - ($(date +%s) - start) ))
      pack_run "$run" "$out/${config}_$name.tar.xz"
      [ "$limit" -le 30 ] && break
    done
    [ -f /tmp/warp-cache-saved ] || { tar cJf "$out/warp-cache.tar.xz" -C /root/.cache warp 2>/dev/null && touch /tmp/warp-cache-saved; }
    ;;
  seeds)  # the CPU recipe's stages and its PPO-continued control at several seeds: bench/gpu_seeds.sh
    setup
    bash bench/gpu_seeds.sh "$limit" "$@"
    ;;
  side)  # runs side by side, each NAME=CONFIG [ARG...]: bench/gpu_side.sh
    setup
    bash bench/gpu_side.sh "$limit" "$@"
    ;;
  bare)  # what `make train` runs on a GPU: the default plan's two stages, then Table 1 and Figure 1
    setup
    start=$(date +%s)
    timeout "$limit" python3 -m train.cli.train "$@" log.progress=false 2>&1 | grep -v "Warp CUDA\|absl\|read only" \
      | tee "$out/bare.log"
    echo "[gpu_session] bare: exit ${PIPESTATUS[0]}, $(( $(date +%s) - start )) s wall" | tee -a "$out/bare.log"
    for run in runs/gpu_ppo runs/gpu_grpo; do [ -d "$run" ] && pack_run "$run" "$out/$(basename "$run").tar.xz"; done
    ;;
  table)
    setup
    table1 "/tmp/runs/$1" "/tmp/runs/$2" "$1-$2" table.log
    ;;
esac
