"""One training run: its settings (config), its device mesh (sharding), the jitted update (trainer), the loop that
runs, logs, checkpoints, validates and tests it (loop), its checkpoints, its folder (rundir), its metrics, and
its policy exported to the OpenVLA-OFT layout (export)."""
