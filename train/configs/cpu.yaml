# CPU demo (`make train` without a GPU): tiny policy, PPO on the four directions, physics-only
# observations (render off: proprio + instruction, blank images), sized for a 2-core machine.
stage: ppo
seed: 0
num_updates: 40
decisions_per_update: 8
out_dir: runs/cpu
env:
  num_worlds: 16
  impl: jax
  render: false
  instructions: directions
  domain_randomization: false
policy:
  name: tiny
  seed: 0
ppo:
  lr: 5.0e-5
  value_lr: 1.0e-3
  epochs: 2
  minibatches: 2
checkpoint:
  every: 5
  keep: 3
eval:
  every: 0
  episodes_per_instruction: 16
