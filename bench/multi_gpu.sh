#!/usr/bin/env bash
# Issue 6 on one multi-GPU host: data-parallel scaling of the full RL iteration, and the same short PPO
# run (same global batch) on 1, 2, 4, ... GPUs with its learning curves compared.
#   bash bench/multi_gpu.sh [OUT_DIR]          (the package importable: `pip install -e .` or PYTHONPATH)
# Env: DEVICES (default 1,2,4,... up to all GPUs), UPDATES (default 5), WORLDS_PER_GPU (default 1024),
#      CONFIG (training config, default gpu). A CPU dry run: XLA_FLAGS=--xla_force_host_platform_device_count=2
#      CONFIG=cpu WORLDS_PER_GPU=8 UPDATES=2 bash bench/multi_gpu.sh /tmp/scaling
set -euo pipefail
out=${1:-bench/results}
updates=${UPDATES:-5}
per_gpu=${WORLDS_PER_GPU:-1024}
config=${CONFIG:-gpu}
py=${PYTHON:-python3}
total=$($py -c 'import jax; print(jax.device_count())')
devices=${DEVICES:-$($py -c "from train.bench.iteration import device_counts; print(','.join(map(str, device_counts())))")}
echo "[multi_gpu] $total device(s); scaling over $devices; results to $out"

# Weak scaling: WORLDS_PER_GPU worlds per device of the training config's iteration.
$py -m train.cli.bench --parts matmul,iteration --devices "$devices" --iteration-configs "$config" \
    "num_worlds=$per_gpu" --out "$out" --tag "scaling"

# Strong scaling of one run: the global batch of the largest device count, on every device count.
largest=${devices##*,}
worlds=$((per_gpu * largest))
runs=()
for d in ${devices//,/ }; do
    run=runs/scaling/${d}gpu
    $py -m train.cli.train "$config" num_updates="$updates" num_worlds="$worlds" mesh.devices="$d" \
        checkpoint.every="$updates" log.progress=false --out "$run" --no-resume --no-eval
    runs+=("$run")
    mkdir -p "$out/scaling-curves"
    cp "$run/metrics.jsonl" "$out/scaling-curves/${d}gpu.jsonl"
done
# Float tolerance: reduction order differs with the device count, and contacts amplify it (2 forced CPU
# devices, CPU config: policy and value loss within 0.6% after one update).
$py -m train.cli.curves "${runs[@]}" --rtol 1e-2 --atol 1e-4 | tee "$out/scaling-curves/comparison.txt"
