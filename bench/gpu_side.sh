#!/usr/bin/env bash
# Training runs side by side on one lent card (the step `side` of bench/gpu_session.sh, which sets up the bundle and
# the environment first), each a NAME=CONFIG [ARG...] word:
#   bash bench/gpu_session.sh side SECONDS "rl_s7=cpu_pixels_objects_rl_only seed=7 policy.seed=7" ...
# Runs live in /tmp/runs/NAME (a later call on the warm machine resumes them; --init-from /tmp/init/RUN reads a run
# carried under .gpu/init/); each one's log and run folder (no optimiser state) come back as $OUT/NAME.tar.xz.
set -u
limit=${1:?SECONDS NAME=CONFIG...}
shift
out=${OUT:-/tmp/out}
mkdir -p "$out" /tmp/runs/logs
[ -d .gpu/init ] && mkdir -p /tmp/init && cp -r .gpu/init/. /tmp/init/
end=$(( $(date +%s) + limit ))

one() {  # NAME=CONFIG ARG...: trains until done or the call's end, then packs what it has
  local name=${1%%=*} rest=${1#*=}
  local left=$(( end - $(date +%s) - 20 ))
  read -r -a words <<< "$rest"
  if [ "$left" -gt 0 ]; then
    timeout "$left" python3 -m train.cli.train "${words[@]}" "out_dir=/tmp/runs/$name" log.progress=false 2>&1 \
      | grep -v "Warp CUDA\|absl\|read only" >> "/tmp/runs/logs/$name.log"
  fi
  echo "[gpu_side] $name: exit ${PIPESTATUS[0]} at $(date +%T)" >> "/tmp/runs/logs/$name.log"
  (cd /tmp/runs && tar cJf "$out/$name.tar.xz" --exclude=train_state --exclude=tensorboard --exclude=latest \
    "logs/$name.log" $(ls -d "$name" 2>/dev/null))
}

start=$(date +%s)
for spec in "$@"; do one "$spec" & done
wait
echo "[gpu_side] $(( $(date +%s) - start )) s wall; $(nvidia-smi --query-gpu=name --format=csv,noheader)"
for spec in "$@"; do tail -n 2 "/tmp/runs/logs/${spec%%=*}.log"; done
