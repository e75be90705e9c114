"""The shipped OpenVLA-OFT 7B recipes (train/configs/gpu_7b*.yaml) against the paper's settings, checked from
resolved configs and abstract shapes only (the 7B weights are never built), and the fast random init
(policies.init) that random-weights measurement runs use."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from mjx_cdpr import tasks
from policies import OpenVLAOFT, build_word_tokenizer, get_config, prompts
from policies.init import init_rules, leaf_specs, random_init, random_state
from policies.lora import LoRALinear, LoRAParam
from policies.model import HEAD_MODULES
from train.run.config import ConfigError, load_config
from train.run.trainer import policy_config, policy_tokenizer

CONFIGS = ("gpu_7b", "gpu_7b_grpo")
PAPER_TRAINABLE = 309e6  # LoRA + action head + value head + log-std (openvla-oft.md section 5)


def resolved(name, *overrides):
    cfg = load_config(name, list(overrides))
    env_cfg = cfg.env
    return cfg, env_cfg, policy_config(cfg, env_cfg, value_head=cfg.stage == "ppo")


def abstract_model(pcfg):
    return nnx.eval_shape(lambda: OpenVLAOFT(pcfg, rngs=nnx.Rngs(0)))


def count(state) -> int:
    return sum(x.size for x in jax.tree.leaves(state))


@pytest.mark.parametrize("name", CONFIGS)
def test_7b_config_resolves_to_the_papers_settings(name):
    """Catches a 7B recipe drifting from the paper's: e.g. inheriting the small policy's lr 3e-4, fp32
    base weights (28 GB), remat off, a proprio token the paper did not have, 64 px cameras."""
    cfg, env_cfg, pcfg = resolved(name)
    assert pcfg.name == "openvla-7b" and cfg.policy.pretrained == "" and cfg.policy.random_weights is False
    assert (pcfg.lora_rank, pcfg.lora_alpha, pcfg.train_base) == (32, 16.0, False)
    assert (pcfg.dtype, pcfg.base_dtype, pcfg.param_dtype) == ("bfloat16", "bfloat16", "float32")
    assert pcfg.remat is True
    assert pcfg.proprio_dim == 0, "the paper's policy has no proprio token"
    assert env_cfg.render and env_cfg.camera_size == 224 and pcfg.camera_size == pcfg.tower_size == 224
    assert pcfg.log_std_init == -1.2 and pcfg.chunk == 8 and pcfg.action_dim == 5
    prompt_table, _ = prompts.tokenize_instructions(
        policy_tokenizer(cfg.replace(policy=dataclasses.replace(cfg.policy, random_weights=True)), pcfg),
        tasks.INSTRUCTIONS,
        cfg.policy.max_prompt_len,
    )
    assert prompt_table.shape[1] == 32
    if name == "gpu_7b":
        ppo = cfg.ppo
        assert cfg.stage == "ppo" and env_cfg.instructions == "directions" and pcfg.value_head
        assert (ppo.lr, ppo.value_lr) == (1e-5, 1e-4)
        assert (ppo.gamma, ppo.lam, ppo.clip, ppo.value_clip) == (0.99, 0.95, 0.2, 0.2)
        assert (ppo.ent_coef, ppo.vf_coef, ppo.max_grad_norm, ppo.epochs) == (0.01, 0.5, 1.0, 4)
        assert ppo.normalize_advantages
        section = ppo
    else:
        grpo = cfg.grpo
        assert cfg.stage == "grpo" and env_cfg.instructions == "all" and not pcfg.value_head
        assert (grpo.mode, grpo.group_size, grpo.kl_coef, grpo.adv_clip) == ("step", 2, 0.0, 6.0)
        assert (grpo.lr, grpo.clip, grpo.ent_coef, grpo.max_grad_norm, grpo.epochs) == (1e-5, 0.2, 0.01, 1.0, 4)
        section = grpo
    # about the paper's 24 x 170 (PPO) / 20 x 170 (GRPO) decisions per update, in micro-batches of 64 samples
    samples = cfg.num_worlds * cfg.decisions_per_update
    assert 3000 <= samples <= 5000, samples
    assert samples // (section.minibatches * section.grad_accum) == 64
    assert cfg.eval.batch_size <= 64, "a validator forward of 800 7B samples does not fit one card"


@pytest.mark.parametrize("name", CONFIGS)
def test_7b_trainable_parameters_are_the_papers_309m(name):
    """Trainable = LoRA r32 on every linear layer + action head (+ value head) + log-std, from abstract
    shapes. Catches LoRA missing from a layer family, trained base weights, a proprio projector."""
    _, _, pcfg = resolved(name)
    model = abstract_model(pcfg)
    trainable = count(nnx.state(model, model.trainable_filter()))
    ppo_model = model if pcfg.value_head else abstract_model(dataclasses.replace(pcfg, value_head=True))
    paper_set = count(nnx.state(ppo_model, ppo_model.trainable_filter()))  # with the value head
    assert abs(paper_set / PAPER_TRAINABLE - 1) < 0.01, (
        f"{name}: {paper_set:,} trainable parameters with the value head, the paper's ~309 M"
    )
    if not pcfg.value_head:  # GRPO: the same set less the value head
        assert model.value_head is None
        assert trainable == paper_set - count(nnx.state(ppo_model.value_head)), (trainable, paper_set)
    loras = [(path, m) for path, m in nnx.iter_graph(model) if isinstance(m, LoRALinear)]
    families = {
        "llm": sum(p[0] == "language_model" for p, _ in loras),
        "projector": sum(p[0] == "projector" for p, _ in loras),
        "towers": sum(p[0] == "vision_backbone" for p, _ in loras),
    }
    assert families == {
        "llm": 7 * pcfg.llm.layers,
        "projector": 3,
        "towers": 4 * (pcfg.dino.num_blocks_used + pcfg.siglip.num_blocks_used),
    }, families
    assert {(m.rank, m.scale) for _, m in loras} == {(32, 0.5)}
    # every other linear layer is a fully trained head; base kernels are frozen bf16, adapters float32
    for path, module in nnx.iter_graph(model):
        if isinstance(module, nnx.Linear):
            assert path[0] in HEAD_MODULES, path
    frozen = nnx.state(model, nnx.Not(model.trainable_filter()))
    assert {x.dtype for x in jax.tree.leaves(frozen)} == {jnp.dtype(jnp.bfloat16)}
    assert {x.dtype for x in jax.tree.leaves(nnx.state(model, model.trainable_filter()))} == {jnp.dtype("float32")}
    assert count(nnx.state(model, LoRAParam)) == sum(32 * (m.in_features + m.out_features) for _, m in loras)


def test_7b_config_without_weights_needs_the_explicit_measurement_flag(tmp_path):
    """Catches a 7B run silently training on random weights, and the flag not reaching the tokenizer."""
    cfg, _, pcfg = resolved("gpu_7b")
    with pytest.raises(ConfigError, match=r"policy\.pretrained=.*policy\.random_weights=true"):
        policy_tokenizer(cfg, pcfg)
    cfg, _, pcfg = resolved("gpu_7b", "policy.random_weights=true")
    tokenizer = policy_tokenizer(cfg, pcfg)
    assert tokenizer.convert_tokens_to_ids(prompts.MARKER_TOKEN) == 3  # the word-level tokenizer
    table, _ = prompts.tokenize_instructions(tokenizer, tasks.INSTRUCTIONS, cfg.policy.max_prompt_len)
    assert table.max() < pcfg.llm.vocab_size
    with pytest.raises(ConfigError, match="policy.random_weights"):
        load_config("gpu_7b", [f"policy.pretrained={tmp_path}", "policy.random_weights=true"])
    with pytest.raises(ConfigError, match="policy.random_weights"):
        load_config("gpu_7b", ["policy.random_weights=yes please"])
    # the default of the other configs is unchanged
    assert load_config("cpu").policy.random_weights is False


def test_random_weights_run_uses_the_fast_init_and_says_so(tmp_path, capsys, monkeypatch):
    """build_policy with policy.random_weights: policies.random_init, and one WARNING line in the log."""
    from conftest import train_test_config

    import policies
    from train.run.trainer import build_policy

    calls = []

    def spy(pcfg, seed=0):
        calls.append((pcfg.name, seed))
        return random_init(pcfg, seed)

    monkeypatch.setattr(policies, "random_init", spy)
    cfg = train_test_config(tmp_path, policy={"random_weights": True, "seed": 3})
    agent, trainable, frozen, pcfg = build_policy(cfg, cfg.env)
    assert calls == [("tiny", 3)]
    lines = [line for line in capsys.readouterr().out.splitlines() if "RANDOM weights" in line]
    assert len(lines) == 1 and "WARNING" in lines[0] and "measurement only" in lines[0], lines
    assert "policy.pretrained=" in lines[0] and "word-level tokenizer" in lines[0]
    # without the flag: the model's own constructor, no warning
    build_policy(train_test_config(tmp_path), cfg.env)
    assert len(calls) == 1 and "RANDOM" not in capsys.readouterr().out


# ----------------------------------------------------------------------------------------------- random init

TINY = get_config("tiny", use_film=True)  # every module type: towers, FiLM, projector, Llama, proprio, heads


@pytest.fixture(scope="module")
def tiny_random():
    return random_init(TINY, 0)


def _flat(model):
    return {path: np.asarray(v.get_value(), np.float32) for path, v in nnx.to_flat_state(nnx.state(model))}


def test_random_init_is_a_sane_network(tiny_random):
    """Catches the benchmark's old init (uniform +-0.02 on every leaf: norm scales and LayerScale ~0,
    log-std ~0, LoRA B nonzero): constants must be the model's own, random leaves its own scale."""
    ours, own = _flat(tiny_random), _flat(OpenVLAOFT(TINY, rngs=nnx.Rngs(0)))
    assert ours.keys() == own.keys()
    rules = init_rules(TINY)
    assert set(rules) == set(ours)
    for path, value in ours.items():
        kind, _ = rules[path]
        if kind == "const":
            np.testing.assert_array_equal(value, own[path], err_msg=str(path))
        elif value.size >= 256:
            assert abs(value.std() / own[path].std() - 1) < 0.2, (path, value.std(), own[path].std())
            assert abs(value.mean()) < 0.2 * value.std(), path
    for path, value in ours.items():
        if path[-1] == "lora_b":
            assert not value.any(), path
    assert (ours[("log_std",)] == TINY.log_std_init).all()
    assert ours[("vision_backbone", "featurizer", "blocks", 0, "ls1")].min() == 1.0
    # dtypes follow the config (bf16 base here)
    bf16 = random_init(dataclasses.replace(TINY, base_dtype="bfloat16"), 0)
    assert bf16.language_model.layers[0].q_proj.kernel[...].dtype == jnp.bfloat16
    assert bf16.language_model.layers[0].q_proj.lora_a[...].dtype == jnp.float32


def test_random_init_forward_is_finite_and_lora_is_off(tiny_random):
    tokens, mask = prompts.tokenize_instructions(build_word_tokenizer(), ["move left", "move to cup"], 24)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (2, TINY.num_images, TINY.camera_size, TINY.camera_size, 3), dtype=np.uint8)
    proprio = rng.normal(size=(2, TINY.proprio_dim)).astype(np.float32)
    out = nnx.jit(lambda m, *a: m(*a))(tiny_random, *map(jnp.asarray, (images, tokens, mask, proprio)))
    assert np.isfinite(out.mean).all() and np.isfinite(out.value).all()
    assert np.abs(out.mean).max() < 1.0, "the action mean starts unsaturated (small output layer)"
    assert np.abs(np.asarray(out.mean[0] - out.mean[1])).max() > 0, "the output depends on the input"


def test_random_init_seeds_and_subsets(tiny_random):
    """Same seed -> same weights (a random-weights run's frozen base is reproducible for --init-from);
    another seed -> other weights; random_state of a subset draws exactly random_init's values."""
    again, other = _flat(random_init(TINY, 0)), _flat(random_init(TINY, 1))
    ours = _flat(tiny_random)
    key = ("language_model", "layers", 0, "q_proj", "kernel")
    np.testing.assert_array_equal(again[key], ours[key])
    assert not np.array_equal(other[key], ours[key])
    model = abstract_model(TINY)
    subset = random_state(TINY, 0, model.trainable_filter())
    for path, value in nnx.to_flat_state(subset):
        np.testing.assert_array_equal(np.asarray(value.get_value(), np.float32), ours[path], err_msg=str(path))


def test_random_init_compiles_per_shape_not_per_leaf_or_seed():
    """Catches the init the 7B took minutes for: a program per leaf or initialiser, or a recompile per seed.
    (One jit returning every leaf is no better: XLA's compile time grows with the number of outputs.)"""
    from jax import monitoring

    cfg = get_config("tiny", use_film=True, head_hidden=40, projector_dim=88)  # shapes no other test compiled
    model = abstract_model(cfg)
    specs = [spec for _, spec in leaf_specs(model, nnx.state(model))]
    shapes = {(shape, dtype) for shape, dtype, kind, _ in specs if kind == "random"}
    assert len(specs) > 4 * len(shapes)
    compiles = []

    def listen(event, duration, **_):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(duration)

    monitoring.register_event_duration_secs_listener(listen)
    try:
        jax.block_until_ready(nnx.state(random_init(cfg, 5)))
        first = len(compiles)
        jax.block_until_ready(nnx.state(random_init(cfg, 6)))
    finally:
        monitoring.unregister_event_duration_listener(listen)
    assert 1 <= first <= len(shapes), f"{first} compiles for {len(specs)} leaves of {len(shapes)} random shapes"
    assert len(compiles) == first, f"another seed compiled {len(compiles) - first} more programs"
