# Debugging move-to-<object> without a GPU (never for reported results): the tiny policy on the CPU,
# no rendering, and a privileged observation: proprio also holds the target's offset from the tool
# (env.privileged_obs). It shows whether PPO, the reward and the episode limits can learn the task when
# the policy is told where the target is; the pixel recipes must find it in the cameras instead.
#   make train TRAIN_ARGS="cpu_objects"
base: cpu
num_updates: 40
out_dir: runs/cpu_objects
env:
  instructions: all
  privileged_obs: true
eval:
  test_directions: 8
  test_per_object: 8
