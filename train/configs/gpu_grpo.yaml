# GPU recipe, stage 2: GRPO continuation of runs/gpu_ppo (LoRA / action head / log-std; no value head),
# instructions widened to the four directions + move to <object>, the paper's step-level groups (G = 2).
base: gpu
stage: grpo
num_updates: 200
out_dir: runs/gpu_grpo
env:
  instructions: all
grpo:
  mode: step
  group_size: 2
  lr: 5.0e-5
  ent_coef: 0.01
  kl_coef: 0.0
  epochs: 4
  minibatches: 16       # 1024 step groups (2048 candidate chunks) per minibatch,
  grad_accum: 4         # in micro-batches of 512 chunks
eval:
  every: 20
  episodes_per_instruction: 50
