# CPU demo (`make train` without a GPU): tiny policy, PPO on the four directions, physics-only
# observations (render off: proprio + instruction, blank images), sized for a 2-core machine.
# 64 worlds cost 2x the time of 16 per step on MJX-Warp's CPU backend (4x the data).
stage: ppo
seed: 0
num_updates: 36
num_worlds: 64
decisions_per_update: 4      # one 4-decision episode per world per update
out_dir: runs/cpu
env:
  impl: warp
  render: false
  instructions: directions
  domain_randomization: false
policy:
  name: tiny
  seed: 0
  overrides:
    log_std_init: -0.5      # std 0.6: PPO's clip bounds the mean's step per update in units of std
ppo:
  lr: 5.0e-4            # LoRA + heads, from a near-zero action-head init
  ent_coef: 0.0         # the squashed-Gaussian entropy bonus pulls the mean back to 0 (away from success)
  value_lr: 1.0e-3
  epochs: 4
  minibatches: 4
checkpoint:
  every: 6
  keep: 3
eval:
  every: 0                    # no validation: the final table reports the latest checkpoint
  test_directions: 16         # test scenes per direction (the paper's protocol has 100: mjx-cdpr-eval)
  test_per_object: 0
  batch_size: 64
