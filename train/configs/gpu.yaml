# GPU recipe, stage 1: small policy trained from scratch on rendered views (MJX-Warp physics + renderer),
# PPO on the four directions. Stage 2 is gpu_grpo.yaml (`make train` runs both).
stage: ppo
seed: 0
num_updates: 200
decisions_per_update: 16
out_dir: runs/gpu_ppo
env:
  num_worlds: 1024
  impl: warp
  render: true
  image_size: 64
  instructions: directions
policy:
  name: small
  seed: 0
  max_prompt_len: 32
ppo:
  lr: 1.0e-4
  value_lr: 3.0e-4
  epochs: 4
  minibatches: 16       # 1024 samples per minibatch,
  grad_accum: 4         # in micro-batches of 256 (~13 GB of activations; 2048 at once needed 101 GB)
  bootstrap_truncation: false   # the views show neither the episode start nor the clock (see PPOSection)
checkpoint:
  every: 10
  keep: 3
eval:
  every: 20
  episodes_per_instruction: 100
