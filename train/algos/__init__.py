"""The RL algorithms as pure functions over pytrees: the agent (the policy's functions), the rollout scan, GAE, the
PPO and GRPO losses and group rollouts, the optimiser and its epochs x minibatches loop. No config files, no
folders, no devices: a run (train.run) wires them into one jitted update."""
