# The RL-only control of cpu_pixels_objects (ours): the same environment, policy, reward (env.hold) and PPO, without
# the help its training has that the paper's RL does not: no perception warm-up, no auxiliary loss (so no
# auxiliary head for the action head to read) and the critic reads the policy's features only.
#   mjx-cdpr-train cpu_pixels_objects_rl_only seed=7 policy.seed=7
base: cpu_pixels_objects
out_dir: runs/cpu_pixels_objects_rl_only
policy:
  overrides:
    aux_to_action: false
ppo:
  critic: features
  aux_coef: 0.0
  aux_direction_weight: 0.0
  aux_warmup_steps: 0
