# CPU demo (`make train` without a GPU): tiny policy, PPO on the four directions, physics-only
# observations (render off: proprio + instruction, blank images), sized for a 2-core machine.
stage: ppo
seed: 0
num_updates: 45
decisions_per_update: 8
out_dir: runs/cpu
env:
  num_worlds: 16
  impl: warp
  render: false
  instructions: directions
  domain_randomization: false
policy:
  name: tiny
  seed: 0
ppo:
  lr: 1.0e-3            # LoRA + heads, from a near-zero action-head init
  ent_coef: 0.0         # the squashed-Gaussian entropy bonus pulls the mean back to 0 (away from success)
  value_lr: 1.0e-3
  epochs: 8            # SGD is cheap next to the rollout on CPU
  minibatches: 4
checkpoint:
  every: 5
  keep: 3
eval:
  every: 0
  episodes_per_instruction: 16
