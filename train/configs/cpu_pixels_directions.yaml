# The paper's stage one from pixels on the 2-core CPU: PPO on the four directions alone, with the policy of
# cpu_pixels_objects (every weight trains, FiLM, sine-cosine positions, the keypoint auxiliary head read by the
# action head), so its checkpoint is the one cpu_pixels_widen_grpo widens to all twelve instructions.
# No perception warm-up here: the directions name no object; the auxiliary head learns their goal points.
#   make train TRAIN_ARGS="cpu_pixels_directions"
base: cpu_pixels_objects
num_updates: 48               # cpu_pixels' length: its four directions reach 100% on the test scenes
out_dir: runs/cpu_pixels_directions
env:
  instructions: directions
  object_share: -1            # the default (a directions-only run has no object episodes to share)
ppo:
  aux_warmup_steps: 0
