#!/usr/bin/env bash
# The CPU recipe's two stages and the PPO-continued control at several training seeds, side by side on one lent card
# (the step `seeds` of bench/gpu_session.sh, which sets up the bundle and the environment first):
#   bash bench/gpu_session.sh seeds SECONDS SEED...
# Per seed: cpu_pixels_objects (seed=S policy.seed=S), then from its selected checkpoint cpu_pixels_objects_grpo and
# cpu_pixels_objects_ppo_continued at once. Runs live in /tmp/runs (a later call resumes them); each seed's logs and
# run folders (no optimiser state) come back as $OUT/seed<S>.tar.xz.
set -u
limit=${1:?SECONDS SEED...}
shift
out=${OUT:-/tmp/out}
mkdir -p "$out" /tmp/runs
end=$(( $(date +%s) + limit ))

train() {  # config and arguments; stops at the call's end (the run resumes in the next call)
  local left=$(( end - $(date +%s) ))
  [ "$left" -gt 20 ] || return 1
  timeout "$left" python3 -m train.cli.train "$@" log.progress=false 2>&1 | grep -v "Warp CUDA\|absl\|read only"
  return "${PIPESTATUS[0]}"
}

seed_runs() {
  local s=$1 r=/tmp/runs logs=/tmp/runs/logs_s$1
  mkdir -p "$logs"
  train cpu_pixels_objects "seed=$s" "policy.seed=$s" "out_dir=$r/ppo_s$s" >> "$logs/ppo.log" || return
  train cpu_pixels_objects_grpo --init-from "$r/ppo_s$s" "out_dir=$r/grpo_s$s" >> "$logs/grpo.log" &
  train cpu_pixels_objects_ppo_continued --init-from "$r/ppo_s$s" "out_dir=$r/ppoc_s$s" >> "$logs/ppoc.log" &
  wait
}

start=$(date +%s)
for s in "$@"; do seed_runs "$s" & done
wait
echo "[gpu_seeds] $(( $(date +%s) - start )) s wall; $(nvidia-smi --query-gpu=name --format=csv,noheader)"
for s in "$@"; do
  (cd /tmp/runs && tar cJf "$out/seed$s.tar.xz" --exclude=train_state --exclude=tensorboard --exclude=latest \
    "logs_s$s" $(ls -d "ppo_s$s" "grpo_s$s" "ppoc_s$s" 2>/dev/null))
  tail -n 3 "/tmp/runs/logs_s$s"/*.log
done
