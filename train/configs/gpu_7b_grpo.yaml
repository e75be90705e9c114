# The paper's own policy, stage 2: GRPO continuing from gpu_7b's selected checkpoint (LoRA, action head
# and log-std; no value head), instructions widened to the four directions + "move to <object>", the
# paper's step-level groups: at every decision G = 2 candidate chunks run from copies of the same state
# and are scored against each other (advantage clipped to +-6); one continues the episode. PPO-clip
# loss + entropy bonus, no KL, lr 1e-5. Everything else (policy, cameras, dtypes, remat, sizes) is
# gpu_7b's.
#
#   mjx-cdpr-train gpu_7b_grpo --init-from runs/gpu_7b policy.pretrained=/path/to/openvla-7b
#   mjx-cdpr-train gpu_7b_grpo policy.random_weights=true num_updates=2     # measurement only
#
# --init-from needs the same base weights as stage 1 (the same snapshot, or random weights from the
# same policy.seed on the same kind of device).
#
# SIZE: ESTIMATED, NOT MEASURED ON A GPU (see gpu_7b.yaml): 4096 decisions (8192 candidate chunks) per
# update (the paper: 20 envs x 170 = 3400), micro-batches of 64 decisions, one forward each for both
# candidates' log-probs; no value head, so a little less memory than stage 1.
base: gpu_7b
stage: grpo
num_updates: 210              # the paper's stage 2: 210 updates (170 h on two A40s)
out_dir: runs/gpu_7b_grpo
env:
  instructions: all
grpo:
  mode: step
  group_size: 2
  continue_with: sample
  lr: 1.0e-5
  clip: 0.2
  ent_coef: 0.01
  kl_coef: 0.0
  adv_clip: 6.0
  max_grad_norm: 1.0
  epochs: 4
  minibatches: 4              # 1024 decisions (2048 candidate chunks) per optimiser step,
  grad_accum: 16              # in 16 micro-batches of 64 decisions
eval:
  every: 10
  episodes_per_instruction: 25
  episodes_per_object: 10
