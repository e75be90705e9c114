"""The trainer, in rooms that point one way (each imports only the rooms below it):

cli/      the command lines (mjx-cdpr-train, -eval, -export, -bench): parse arguments, call the library
bench/    the throughput benchmark's parts
run/      one training run: its config, mesh, trainer, loop, checkpoints, folder, metrics, export
eval/     held-out evaluation: the validator, the report writer and its tables, Figure 1
algos/    the RL algorithms as pure functions: agent, rollout, GAE, PPO, GRPO, the SGD loop
configs/  the shipped YAML recipes
"""
