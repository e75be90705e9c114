# CPU demo (`make train` without a GPU): tiny policy, PPO on the four directions, physics-only
# observations (render off: proprio + instruction, blank images), sized to finish in minutes on 2 cores.
stage: ppo
seed: 0
num_updates: 30
decisions_per_update: 8
out_dir: runs/cpu
env:
  num_worlds: 32
  impl: jax
  render: false
  instructions: directions
  domain_randomization: false
policy:
  name: tiny
  seed: 0
ppo:
  lr: 1.0e-4
  value_lr: 1.0e-3
  epochs: 4
  minibatches: 4
checkpoint:
  every: 5
  keep: 3
eval:
  every: 10
  episodes_per_instruction: 16
