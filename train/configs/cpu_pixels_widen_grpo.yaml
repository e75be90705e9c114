# The paper's order from pixels (its stage two): GRPO step groups from cpu_pixels_directions' selected checkpoint,
# the instruction space widened to all twelve. Stage one never saw "move to <object>", so this stage first runs
# the perception warm-up PPO ran in cpu_pixels_objects (grpo.aux_warmup_*: the auxiliary loss alone on reset
# scenes, the towers learn to find the named object), then GRPO as in cpu_pixels_objects_grpo.
#   make train TRAIN_ARGS="cpu_pixels_widen_grpo --init-from runs/cpu_pixels_directions"
base: cpu_pixels_objects_grpo
out_dir: runs/cpu_pixels_widen_grpo
grpo:
  aux_warmup_steps: 4000
  aux_warmup_scenes: 32768
