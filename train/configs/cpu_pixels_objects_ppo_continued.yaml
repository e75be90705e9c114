# The control for what GRPO adds (ours): cpu_pixels_objects' selected checkpoint continued by PPO for as many
# updates and environment steps as its GRPO stage (cpu_pixels_objects_grpo: 30 updates of 64 worlds x 4
# decisions x G = 2 candidates; here 64 worlds x 8 decisions), on the same scenes and with the same evaluation.
#   mjx-cdpr-train cpu_pixels_objects_ppo_continued --init-from runs/cpu_pixels_objects
base: cpu_pixels_objects
num_updates: 30              # the 40-update runs selected update 29 on seeds 7, 1 and 0
decisions_per_update: 8
out_dir: runs/cpu_pixels_objects_ppo_continued
ppo:
  aux_warmup_steps: 0         # the perception warm-up ran in the first PPO stage (its towers come with --init-from)
checkpoint:
  every: 10
eval:
  every: 10
