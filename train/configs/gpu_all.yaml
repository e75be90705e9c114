# Our own recipe beside the paper's: PPO from scratch on all twelve instructions at once (four directions
# + "move to <object>"), with a value function, on the same policy, cameras and world count as gpu.yaml.
base: gpu
num_updates: 100
out_dir: runs/gpu_all
env:
  instructions: all
eval:
  every: 10
  episodes_per_instruction: 50
  episodes_per_object: 25
