"""The policy side of the training iteration alone, before and after (needs only jax, flax, optax and
transformers: runs on a GPU image without the simulator bundle).

    python3 bench/policy_only.py OUT_DIR

For the small policy as shipped on 2026-12-13 (bench/configs/gpu-2026-12-13.yaml: float32, proprio,
1024 worlds x 16 decisions, 4 epochs x 16 minibatches x micro-batches of 256) and as shipped now
(train/configs/gpu.yaml: bfloat16, no proprio, 4096 worlds x 8 decisions, 2 epochs x 8 minibatches x
micro-batches of 2048): the rollout's policy forward (one batch of every world) and one SGD micro-step
(PPO loss forward + backward + AdamW), each jitted, timed after warm-up (median of repeats), then the
policy's seconds per update they imply: decisions x forward + epochs x minibatches x accum x micro-step.
Also the bf16 matmul rate (chained products) that MFU divides by. Writes OUT_DIR/policy_only.json.
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjx_cdpr.instructions import INSTRUCTIONS  # noqa: E402
from policies import OpenVLAOFT, distribution, get_config, prompts  # noqa: E402
from policies.flops import forward_flops  # noqa: E402
from policies.tokenizer import build_word_tokenizer  # noqa: E402
from train.algos import ppo as ppo_lib  # noqa: E402
from train.algos.agent import build_agent  # noqa: E402
from train.algos.update import accumulated_grads, make_optimizer  # noqa: E402
from train.run.config import PPOSection  # noqa: E402

SMALL = False


def median_time(fn, *args, repeats=5):
    out = jax.block_until_ready(fn(*args))  # compile
    for _ in range(2):
        out = jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def matmul_rate(n=8192, chain=16):
    if SMALL:
        n, chain = 512, 2
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.bfloat16)
    b = (jax.random.normal(jax.random.key(1), (n, n), jnp.float32) / np.sqrt(n)).astype(jnp.bfloat16)
    f = jax.jit(lambda x, y: jax.lax.fori_loop(0, chain, lambda _, acc: acc @ y, x))
    seconds, _ = median_time(f, a, b)
    return 2 * n**3 * chain / seconds


def measure(config_path: pathlib.Path, matmul: float) -> dict:
    tree = yaml.safe_load(config_path.read_text())
    base = tree.get("base")
    if base:
        parent = yaml.safe_load((config_path.parent / f"{base}.yaml").read_text())
        parent.update({k: v for k, v in tree.items() if k != "base"})
        tree = parent
    overrides = dict(tree["policy"].get("overrides", {}))
    size = tree["env"]["camera_size"]
    overrides.update(camera_size=size, chunk=8)
    pcfg = get_config(tree["policy"]["name"], **overrides)
    model = OpenVLAOFT(pcfg, rngs=__import__("flax").nnx.Rngs(0))
    tok = build_word_tokenizer()
    max_len = tree["policy"].get("max_prompt_len", 32)
    agent, trainable, frozen = build_agent(
        model,
        INSTRUCTIONS,
        lambda ins: prompts.tokenize_instructions(tok, ins, max_len),
        distribution,
        pcfg.num_images,
        pcfg.camera_size,
    )
    ppo = tree["ppo"]
    worlds, decisions = tree["num_worlds"], tree["decisions_per_update"]
    epochs, minibatches, accum = ppo["epochs"], ppo["minibatches"], ppo.get("grad_accum", 1)
    if SMALL:  # a quick check of the script on the CPU
        worlds, decisions, epochs, minibatches, accum = 4, 2, 1, 1, 1
    samples = worlds * decisions
    micro = samples // (minibatches * accum)
    key = jax.random.PRNGKey(0)

    def obs_of(batch):
        return {
            "pixels/overview": jax.random.randint(key, (batch, size, size, 3), 0, 255).astype(jnp.uint8),
            "pixels/wrist": jax.random.randint(jax.random.fold_in(key, 1), (batch, size, size, 3), 0, 255).astype(
                jnp.uint8
            ),
            "proprio": jax.random.normal(key, (batch, 5)),
            "instruction": jnp.arange(batch, dtype=jnp.int32) % 4,
        }

    params = (trainable, frozen)
    act = jax.jit(agent.act)
    fwd_s, _ = median_time(act, params, obs_of(worlds), jax.random.split(key, worlds))
    section = PPOSection(lr=ppo["lr"], value_lr=ppo.get("value_lr", 1e-3))
    optimizer = make_optimizer(section.lr, section.max_grad_norm, section.value_lr)
    opt_state = optimizer.init(trainable)
    batch = {
        "obs": obs_of(micro),
        "action": jnp.tanh(jax.random.normal(key, (micro, 8, 5))) * 0.9,
        "log_prob": jnp.zeros(micro),
        "value": jnp.zeros(micro),
        "advantages": jax.random.normal(key, (micro,)),
        "returns": jnp.zeros(micro),
    }
    loss = ppo_lib.make_ppo_loss(agent, frozen, section)

    @jax.jit
    def sgd_step(trainable, opt_state, batch):
        _, metrics, grads = accumulated_grads(loss, trainable, batch, 1)
        updates, opt_state = optimizer.update(grads, opt_state, trainable)
        return optax.apply_updates(trainable, updates), opt_state, metrics["policy_loss"]

    sgd_s, _ = median_time(sgd_step, trainable, opt_state, batch)
    width = agent.token_table.shape[1]
    fwd_flops = forward_flops(pcfg, worlds, width)
    sgd_flops = 3 * forward_flops(pcfg, micro, width)
    steps = epochs * minibatches * accum
    policy_per_update = decisions * fwd_s + steps * sgd_s
    return {
        "config": str(config_path.relative_to(ROOT)),
        "policy_dims": {
            "llm": pcfg.llm.hidden,
            "layers": pcfg.llm.layers,
            "tower_width": pcfg.dino.width,
            "dtype": pcfg.dtype,
            "proprio_dim": pcfg.proprio_dim,
            "tokens": pcfg.sequence_length(width),
        },
        "gflop_per_sample_forward": forward_flops(pcfg, 1, width) / 1e9,
        "worlds": worlds,
        "decisions_per_update": decisions,
        "sgd_steps_per_update": steps,
        "micro_batch": micro,
        "rollout_forward_s": fwd_s,
        "rollout_forward_samples_per_s": worlds / fwd_s,
        "rollout_forward_mfu": fwd_flops / fwd_s / matmul,
        "sgd_micro_step_s": sgd_s,
        "sgd_samples_per_s": micro / sgd_s,
        "sgd_mfu": sgd_flops / sgd_s / matmul,
        "policy_seconds_per_update": policy_per_update,
        "control_steps_per_update": samples * 8,
        "policy_bound_control_steps_per_s": samples * 8 / policy_per_update,
        "peak_memory_gb": (jax.devices()[0].memory_stats() or {}).get("peak_bytes_in_use", 0) / 2**30,
    }


def main(out_dir: str) -> None:
    global SMALL
    SMALL = jax.default_backend() == "cpu"
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result = {"device": jax.devices()[0].device_kind, "jax": jax.__version__}
    result["bf16_matmul_tflops"] = matmul_rate() / 1e12
    print(json.dumps(result), flush=True)
    (out / "policy_only.json").write_text(json.dumps(result, indent=1))
    for name in ("bench/configs/gpu-2026-12-13.yaml", "train/configs/gpu.yaml"):
        try:
            result[name] = measure(ROOT / name, result["bf16_matmul_tflops"] * 1e12)
        except Exception as err:  # keep what was measured
            result[name] = {"error": f"{type(err).__name__}: {str(err)[:300]}"}
        print(name, json.dumps(result[name]), flush=True)
        (out / "policy_only.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/tmp/out")
