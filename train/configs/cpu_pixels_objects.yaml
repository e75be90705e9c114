# "Move to <object>" from pixels on the 2-core CPU (ours, not the paper's setting): the tiny policy sees
# only the two 32 px cameras and the instruction (no proprio, no privileged state), on all twelve
# instructions. What helps it find the target, each a named option:
#   env.views: workspace      a top-down overview with the table across the image, a wide-angle wrist camera
#   env.object_share: 0.75    three in four training episodes are "move to <object>" (evaluation: the paper's)
#   policy.overrides          every weight trains (the towers' patch and position embeddings too), FiLM
#   ppo.critic: privileged    the value head also reads the target's offset and the tool's position (training)
#   ppo.aux_coef              an auxiliary head learns the target's offset from the policy's features (training)
base: cpu_pixels
num_updates: 400
max_minutes: 60
out_dir: runs/cpu_pixels_objects
env:
  instructions: all
  views: workspace
  object_share: 0.75
policy:
  overrides:
    proprio_dim: 0
    train_base: true
    lora_rank: 0
    use_film: true
ppo:
  critic: privileged
  aux_coef: 1.0
eval:
  test_directions: 100
  test_per_object: 50
  batch_size: 64
