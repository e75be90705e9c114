# Our own recipe beside the paper's: PPO from scratch on all twelve instructions at once (four directions
# + "move to <object>"), on the same policy and world count as gpu.yaml. The policy sees the two cameras
# and the instruction only; the options that help it find the target (each named; see
# cpu_pixels_objects.yaml) are ours, not the paper's:
#   env.views: workspace      top-down overview with the table across the image, 110 deg wrist camera
#   env.object_share: 0.75    three in four training episodes are "move to <object>" (evaluation: the paper's)
#   policy.overrides.use_film the instruction modulates the vision towers (OFT's FiLM)
#   ppo.critic: privileged    the value head also reads the target's offset and the tool's position (training)
#   ppo.aux_coef: 1.0         an auxiliary head learns the target's offset from the policy's features (training)
base: gpu
num_updates: 100
out_dir: runs/gpu_all
env:
  instructions: all
  views: workspace
  object_share: 0.75
policy:
  overrides:
    use_film: true
ppo:
  critic: privileged
  aux_coef: 1.0
eval:
  every: 10
  episodes_per_instruction: 50
  episodes_per_object: 25
