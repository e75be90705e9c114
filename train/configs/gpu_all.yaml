# Our own recipe beside the paper's: PPO from scratch on all twelve instructions at once (four directions
# + "move to <object>"), on the same policy and world count as gpu.yaml. The policy sees the two cameras
# and the instruction only; the options that help it find the target (each named; measured on the CPU in
# cpu_pixels_objects.yaml, not yet on a GPU) are ours, not the paper's:
#   env.views: workspace      top-down overview with the table across the image, 110 deg wrist camera
#   env.object_share: 0.6     three in five training episodes are "move to <object>" (evaluation: the paper's)
#   policy.overrides          FiLM, fixed sine-cosine patch positions, the auxiliary head on keypoints (per camera
#                             4 instruction-queried spatial-softmax points), the action head reading its prediction
#   ppo.critic: privileged    the value head also reads the target's offset and the tool's position (training)
#   ppo.aux_coef              an auxiliary head learns the target's offset from the policy's features (training),
#                             the directions' goal points at aux_direction_weight
#   ppo.aux_warmup_steps      before the first update, supervised steps of that loss alone on reset scenes
base: gpu
num_updates: 100
out_dir: runs/gpu_all
env:
  instructions: all
  views: workspace
  object_share: 0.6
policy:
  overrides:
    use_film: true
    pos_embed: sincos
    aux_source: keypoints
    aux_to_action: true
ppo:
  lr: 1.0e-4                  # every weight trains: on the CPU 5e-4 ran approx_kl 0.04-0.64 an update
  critic: privileged
  aux_coef: 0.25
  aux_direction_weight: 0.1
  aux_direction_axis_m: 0.25  # the directions' label: their axis (cpu_pixels_objects, docs/move-to-object.md)
  aux_warmup_steps: 4000
  aux_warmup_scenes: 65536
  aux_warmup_batch: 256
eval:
  every: 10
  episodes_per_instruction: 50
  episodes_per_object: 25
