# GPU recipe, stage 1 (paper-faithful): the small OpenVLA-OFT-shaped policy from scratch, PPO on the four
# directions. It sees what the paper's policy saw: two 64 px RGB cameras (overview, wrist) and the
# instruction; no proprio (policy.overrides.proprio_dim: 5 is the proprio ablation). Stage 2 is
# gpu_grpo.yaml; `make train` on a GPU runs both.
stage: ppo
seed: 0
num_updates: 30
num_worlds: 4096
decisions_per_update: 8       # two 4-decision episodes per world per update
out_dir: runs/gpu_ppo
env:
  impl: warp
  render: true
  camera_size: 64
  instructions: directions
policy:
  name: small
  seed: 0
  overrides:
    proprio_dim: 0
    log_std_init: -0.5        # std 0.6: PPO's clip bounds each update's step of the mean in units of std
ppo:
  lr: 3.0e-4
  value_lr: 1.0e-3
  ent_coef: 0.0               # the squashed Gaussian's entropy bonus pulls the mean back towards 0
  epochs: 2
  minibatches: 8              # 4096 samples per minibatch (32,768 decisions per update),
  grad_accum: 2               # in micro-batches of 2048 (about 12 MB of activations per sample)
checkpoint:
  every: 5
  keep: 2
eval:
  every: 10                   # validation scenes: checkpoint selection
  episodes_per_instruction: 100
  batch_size: 800
