# GPU recipe, stage 2 (paper-faithful): GRPO continuing from stage 1's selected checkpoint (the whole
# small policy; no value head), instructions widened to the four directions + "move to <object>", the
# paper's step-level groups: at every decision G = 2 candidate chunks run from copies of the same state
# and are scored against each other; one continues the episode.
base: gpu
stage: grpo
num_updates: 60
out_dir: runs/gpu_grpo
env:
  instructions: all
grpo:
  mode: step
  group_size: 2
  lr: 2.0e-4
  ent_coef: 0.0
  kl_coef: 0.0
  epochs: 2
  minibatches: 8              # 4096 decisions (8192 candidate chunks) per minibatch,
  grad_accum: 2               # in micro-batches of 2048 decisions
eval:
  every: 10
  episodes_per_instruction: 50
  episodes_per_object: 25
