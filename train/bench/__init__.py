"""Throughput benchmark: physics, rendering, policy, updates and the full RL iteration, each
beside the sequential C-MuJoCo stack the paper used, measured in one run.

    mjx-cdpr-bench                                   # sizes picked for the device (CPU: minutes)
    mjx-cdpr-bench --parts physics,render --worlds 1024,8192 --image-sizes 128,224
    mjx-cdpr-bench --parts matmul,iteration          # the training recipe's iteration, split by stage

Writes `bench/results/<device>-<date>.json` and `.md`; the JSON is rewritten after every figure,
so a run that dies keeps what it measured. Compile time is reported apart from run time.
Parts: matmul.py (the bf16 rate MFU divides by), baseline.py (sequential C MuJoCo), sim.py (physics,
rendering), policy.py (forward, gradient updates), iteration.py (the training iteration and its split);
suite.py runs the chosen ones in order. The command line is train/cli/bench.py.
"""
