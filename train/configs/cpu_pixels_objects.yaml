# "Move to <object>" from pixels on the 2-core CPU (ours, not the paper's setting): the tiny policy sees
# only the two 32 px cameras and the instruction (no proprio, no privileged state), on all twelve
# instructions. What helps it find the target, each a named option:
#   env.views: workspace      a top-down overview with the table across the image, a wide-angle wrist camera
#   env.object_share: 0.6     three in five training episodes are "move to <object>" (evaluation: the paper's)
#   policy.overrides          every weight trains (the towers' patch and position embeddings too), FiLM, fixed
#                             sine-cosine patch positions, the auxiliary head on keypoints: per camera, 4
#                             instruction-queried spatial-softmax points (expected patch centre + attended token)
#   ppo.critic: privileged    the value head also reads the target's offset and the tool's position (training)
#   ppo.aux_coef              an auxiliary head learns the target's offset from the policy's features (training)
#   ppo.aux_warmup_steps      before the first update, supervised steps of that loss alone on reset scenes
#                             (no physics, no LLM pass): the towers learn to find the named object first
#   aux_direction_weight      that loss also counts the directions' goal points (weight 0.1), and
#   aux_direction_axis_m      a direction's label is its axis at 0.25 m at every step, not its goal point's offset
#                             (which depends on the start the policy cannot see: that head told it to stop short)
#   aux_to_action             the action head reads its prediction (computed from the cameras and the
#                             instruction; stop-gradient): one "move along the predicted offset" for every
#                             instruction
#   env.hold                  a training episode runs past first passage to its limit and every sub-action
#                             within the success radius earns the success bonus: stopping at the target pays
#                             (the paper's configs gpu and gpu_grpo keep its reward and termination)
base: cpu_pixels
num_updates: 111             # the length of the recipe (the wall time is logged)
max_minutes: 0
out_dir: runs/cpu_pixels_objects
env:
  instructions: all
  views: workspace
  object_share: 0.6
  hold: true
policy:
  overrides:
    proprio_dim: 0
    train_base: true
    lora_rank: 0
    use_film: true
    pos_embed: sincos
    aux_source: keypoints     # the pooled vision tokens (vision) stalled at 0.164 m on seed 7; keypoints 0.094 m
    aux_to_action: true
ppo:
  lr: 1.0e-4                  # every weight trains: at the cpu demo's 5e-4 approx_kl ran 0.2-0.6 an update
  critic: privileged
  aux_coef: 0.25
  aux_direction_weight: 0.1
  aux_direction_axis_m: 0.25  # with the goal point's offset (0) seed 1 stopped short of far "move right" goals (93%)
  aux_warmup_steps: 4000      # keypoints at seed 7: 0.116 m at 2500 steps, 0.094 m at 3000, still falling
  aux_warmup_scenes: 32768    # 8192 were memorised (training batches 0.13 m, held-out 0.20 m after 3000 steps)
checkpoint:
  every: 10                   # every validated update is a saved one (the best is chosen among them)
eval:
  every: 20                    # validation scenes (8 per direction, 4 per object) select the checkpoint
  test_directions: 100
  test_per_object: 50
  batch_size: 64
