# The paper's own policy, stage 1: OpenVLA-OFT 7B (LoRA) with PPO on the four directions, on one 80 GB
# GPU. Stage 2 is gpu_7b_grpo.yaml. Settings are the paper's (../shared/spec/rl.md, openvla-oft.md):
# LoRA r 32 / alpha 16 on every linear layer (both towers, projector, Llama), action head + value head
# + log-std trained, lr 1e-5 (LoRA, action head, log-std) and 1e-4 (value head), 224 px cameras, bf16
# base weights and compute, gradient checkpointing, no proprio token, initial log-std -1.2.
#
#   mjx-cdpr-train gpu_7b policy.pretrained=/path/to/openvla-7b          # a local snapshot folder
#   mjx-cdpr-train gpu_7b policy.random_weights=true num_updates=2       # measurement only (no weights)
#
# Without policy.pretrained the run needs policy.random_weights=true: random weights and the word-level
# tokenizer, for timing and memory only (the log says so in a WARNING line); its success means nothing.
# docs/openvla-7b.md: what a run costs, and what is not measured yet.
#
# SIZE: ESTIMATED, NOT MEASURED ON A GPU. 4096 decisions per update (the paper: 24 envs x 170 = 4080)
# as 64 worlds x 64 decisions; the update runs micro-batches of 64 samples. Estimate for one 80 GB H100:
# ~20 GB static (bf16 base 15 GB; 309 M trainable float32 + AdamW moments + gradients 5 GB) plus
# ~0.3-0.5 GB of activations per sample with remat (32 saved 585 x 4096 bf16 layer inputs ~ 0.15 GB, the
# towers' ~0.06 GB, one recomputed layer's internals) -> ~40-50 GB at 64 samples. The rollout and the
# validator forward 64 worlds at a time (no gradients). If it runs out of memory, halve the
# micro-batch by doubling ppo.grad_accum (32); if it fits with room, halve ppo.grad_accum.
stage: ppo
seed: 0
num_updates: 60               # the paper's stage 1 ran 60-320 updates (175 h on two A40s)
num_worlds: 64
decisions_per_update: 64      # 16 four-decision episodes per world per update
out_dir: runs/gpu_7b
env:
  impl: warp
  render: true
  camera_size: 224             # the towers' native resolution: no in-graph resize
  instructions: directions
policy:
  name: openvla-7b
  seed: 0
  max_prompt_len: 32          # token table width: "In: What action should the robot take to ...?\nOut:"
  pretrained: ""              # policy.pretrained=<local snapshot folder> (nothing is downloaded)
  random_weights: false       # true: measurement only, see above
  overrides:
    lora_rank: 32
    lora_alpha: 16.0
    train_base: false         # frozen base: LoRA + action head + value head + log-std train (309 M)
    dtype: bfloat16           # compute
    base_dtype: bfloat16      # frozen base weights, as published
    param_dtype: float32      # trainable weights and their AdamW state
    remat: true               # gradient checkpointing per tower block and Llama layer
    proprio_dim: 0            # no proprio token, as in the paper
    log_std_init: -1.2
ppo:
  lr: 1.0e-5                  # LoRA + action head + log-std
  value_lr: 1.0e-4            # value head
  gamma: 0.99
  lam: 0.95
  clip: 0.2
  value_clip: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 1.0
  epochs: 4
  minibatches: 4              # 1024 samples per optimiser step,
  grad_accum: 16              # in 16 micro-batches of 64 (the memory estimate above)
  normalize_advantages: true
checkpoint:
  every: 5
  keep: 2
eval:
  every: 10                   # validation scenes: checkpoint selection
  episodes_per_instruction: 25
  batch_size: 64              # validator worlds per forward, as the rollout
