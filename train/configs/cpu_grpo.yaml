# CPU demo, stage 2: GRPO step groups (G = 2) continuing from runs/cpu, all twelve instructions. Like the
# CPU demo it sees proprio and blank images, so "move to <object>" has nothing to find the object with:
# this exercises the GRPO path and the two-run table on a CPU, it is not the paper's setting.
#   make train TRAIN_ARGS="cpu_grpo --init-from runs/cpu"
base: cpu
stage: grpo
num_updates: 12
out_dir: runs/cpu_grpo
env:
  instructions: all
grpo:
  mode: step
  group_size: 2
  lr: 2.0e-4
  ent_coef: 0.0
  epochs: 4
  minibatches: 4
checkpoint:
  every: 4
eval:
  test_per_object: 4
