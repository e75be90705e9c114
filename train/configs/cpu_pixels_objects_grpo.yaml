# The paper's stage two from pixels on the 2-core CPU (ours, not the paper's setting): GRPO step groups (G = 2,
# the paper's) continuing from cpu_pixels_objects' selected checkpoint, all twelve instructions, the same policy
# and observation (two 32 px cameras + instruction, no proprio; no value head in GRPO).
#   make train TRAIN_ARGS="cpu_pixels_objects_grpo --init-from runs/cpu_pixels_objects"
# The auxiliary head keeps training (grpo.aux_coef, as in PPO): every weight trains, so the policy-gradient steps
# move the towers too, and the action head reads the head's prediction (aux_to_action); without its loss nothing
# holds that prediction to the target's offset while the features under it change.
base: cpu_pixels_objects
stage: grpo
num_updates: 30              # the 40-update runs selected updates 19 / 29 / 29 (seeds 7 / 1 / 0): none after 29
max_minutes: 0
out_dir: runs/cpu_pixels_objects_grpo
ppo:
  aux_warmup_steps: 0         # the perception warm-up ran in the PPO stage (its towers come with --init-from)
grpo:
  mode: step
  group_size: 2
  lr: 1.0e-4                  # PPO's: every weight trains
  ent_coef: 0.0
  kl_coef: 0.0
  epochs: 4
  minibatches: 4
  aux_coef: 0.25
  aux_direction_weight: 0.1
  aux_direction_axis_m: 0.25
checkpoint:
  every: 10
eval:
  every: 10
