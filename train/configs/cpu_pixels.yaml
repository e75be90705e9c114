# The paper's observation on the 2-core CPU: the cpu demo's PPO on the four directions, but the tiny
# policy sees only the two rendered cameras (32 px, MJX-Warp's CPU ray caster) and the instruction, no
# proprio. About 12 s an update. What `make train` runs on a CPU; the path to tune the pixel recipe on.
base: cpu
num_updates: 48
out_dir: runs/cpu_pixels
env:
  render: true
  camera_size: 32
policy:
  overrides:
    proprio_dim: 0
eval:
  test_directions: 25         # 100 test episodes in all
