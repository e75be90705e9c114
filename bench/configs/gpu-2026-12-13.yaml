# The GPU recipe's stage 1 as shipped on 2026-12-13 (commit b1d6a2e), kept for the benchmark's "before"
# figures: the small policy of that day (float32, 192-wide towers of 4 blocks, a 384-wide 4-layer Llama,
# proprio token), 1024 worlds x 16 decisions, two 64 px cameras, 4 epochs x 16 minibatches x 4 micro-batches.
# Not a training recipe (see train/configs/gpu.yaml).
stage: ppo
seed: 0
num_updates: 200
num_worlds: 1024
decisions_per_update: 16
out_dir: runs/gpu_ppo_2026-12-13
env:
  impl: warp
  render: true
  camera_size: 64
  instructions: directions
policy:
  name: small
  seed: 0
  max_prompt_len: 32
  overrides:
    dino: {width: 192, depth: 5, heads: 3, mlp_dim: 768}
    siglip: {width: 192, depth: 5, heads: 3, mlp_dim: 768}
    llm: {hidden: 384, layers: 4, heads: 6, mlp_dim: 1024}
    projector_dim: 768
    head_hidden: 384
    dtype: float32
    proprio_dim: 5
ppo:
  lr: 1.0e-4
  value_lr: 3.0e-4
  epochs: 4
  minibatches: 16
  grad_accum: 4
checkpoint:
  every: 10
  keep: 3
eval:
  every: 0
