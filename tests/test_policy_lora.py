"""LoRA: identity at init, gradients only through the trainable filter, merge -> export -> reload."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import nnx

from policies import LoRAParam, OpenVLAOFT, distribution, get_config, merge_lora, prompts
from policies.tokenizer import build_word_tokenizer
from policies.weights import export_state_dict, from_state_dict

# the trainer tests' policy size (tests/conftest.py): one block per tower, one LLM layer
CFG = get_config("tiny", llm={"layers": 1}, dino={"depth": 2}, siglip={"depth": 2})
BASE_CFG = dataclasses.replace(CFG, lora_rank=0)


@pytest.fixture(scope="module")
def batch():
    tokens, mask = prompts.tokenize_instructions(build_word_tokenizer(), ["move left", "move to cup"], 20)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (2, CFG.num_images, CFG.camera_size, CFG.camera_size, 3), dtype=np.uint8)
    proprio = rng.normal(size=(2, CFG.proprio_dim)).astype(np.float32)
    return tuple(map(jnp.asarray, (images, tokens, mask, proprio)))


@nnx.jit
def forward(model, images, tokens, mask, proprio):
    return model(images, tokens, mask, proprio)


@pytest.fixture(scope="module")
def lora_model():
    return OpenVLAOFT(CFG, rngs=nnx.Rngs(0))


def test_lora_init_equals_base_model(lora_model, batch):
    base = from_state_dict(export_state_dict(lora_model), BASE_CFG)
    ours, ref = forward(lora_model, *batch), forward(base, *batch)
    np.testing.assert_allclose(ours.mean, ref.mean, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ours.value, ref.value, rtol=1e-6, atol=1e-6)
    # and the adapters are live: a nonzero B changes the output
    perturbed = from_state_dict(export_state_dict(lora_model), CFG)
    b = perturbed.language_model.layers[0].q_proj.lora_b
    b[...] = jnp.ones_like(b[...])
    assert np.abs(forward(perturbed, *batch).mean - ours.mean).max() > 1e-4


def _paths(state):
    return {jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(nnx.to_pure_dict(state))[0]}


def test_trainable_filter_selects_lora_and_heads_only(lora_model):
    trainable = nnx.state(lora_model, lora_model.trainable_filter())
    paths = _paths(trainable)
    lora = _paths(nnx.state(lora_model, LoRAParam))
    assert lora and lora <= paths
    heads = {p for p in paths if p not in lora}
    assert heads and all(
        p.startswith(("['action_head']", "['value_head']", "['log_std']", "['proprio_projector']")) for p in heads
    )
    n_lora_layers = sum(1 for _ in (p for p in lora if p.endswith("['lora_a']")))
    # every dense layer of towers (qkv, proj, fc1, fc2), projector (3) and LLM (7 per layer)
    expected = (CFG.dino.num_blocks_used + CFG.siglip.num_blocks_used) * 4 + 3 + CFG.llm.layers * 7
    assert n_lora_layers == expected
    frozen = _paths(nnx.state(lora_model, nnx.Not(lora_model.trainable_filter())))
    assert any("embed_tokens" in p for p in frozen) and any("['kernel']" in p and "q_proj" in p for p in frozen)


def test_gradients_reach_only_trainable_state(batch):
    model = OpenVLAOFT(CFG, rngs=nnx.Rngs(1))
    graphdef, trainable, frozen = nnx.split(model, model.trainable_filter(), ...)
    frozen_before = jax.tree.map(np.asarray, nnx.to_pure_dict(frozen))

    def loss_fn(trainable):
        out = nnx.merge(graphdef, trainable, frozen)(*batch)
        action = jnp.full(out.mean.shape, 0.3)
        return -distribution.log_prob(out.mean, out.log_std, action).mean() + jnp.mean(out.value**2)

    value_and_grad = jax.jit(jax.value_and_grad(loss_fn))
    loss, grads = value_and_grad(trainable)
    flat = dict(jax.tree_util.tree_flatten_with_path(nnx.to_pure_dict(grads))[0])
    assert jax.tree.structure(nnx.to_pure_dict(grads)) == jax.tree.structure(nnx.to_pure_dict(trainable))
    norms = {jax.tree_util.keystr(k): float(jnp.abs(v).max()) for k, v in flat.items()}
    assert norms["['log_std']"] > 0
    assert norms["['action_head']['fc2']['kernel']"] > 0
    assert norms["['value_head']['fc2']['kernel']"] > 0
    # B gets gradient at init (A's is zero because B = 0), in every tower and the LLM
    for key in (
        "['language_model']['layers'][0]['q_proj']['lora_b']",
        "['vision_backbone']['featurizer']['blocks'][0]['qkv']['lora_b']",
        "['vision_backbone']['fused_featurizer']['blocks'][0]['fc2']['lora_b']",
        "['projector']['fc1']['lora_b']",
    ):
        assert norms[key] > 0, key

    optimizer = optax.chain(optax.clip_by_global_norm(1.0), optax.sgd(1e-3))
    updates, _ = optimizer.update(grads, optimizer.init(trainable), trainable)
    new_trainable = optax.apply_updates(trainable, updates)
    assert value_and_grad(new_trainable)[0] < loss
    jax.tree.map(np.testing.assert_array_equal, frozen_before, jax.tree.map(np.asarray, nnx.to_pure_dict(frozen)))


def test_merge_export_reload_reproduces_lora_output(batch):
    model = OpenVLAOFT(CFG, rngs=nnx.Rngs(2))
    key = jax.random.key(3)
    for _, var in nnx.to_flat_state(nnx.state(model, LoRAParam)):
        key, sub = jax.random.split(key)
        var.set_value(0.1 * jax.random.normal(sub, var.get_value().shape))
    lora_out = forward(model, *batch)
    reloaded = from_state_dict(export_state_dict(model), BASE_CFG)
    out = forward(reloaded, *batch)
    np.testing.assert_allclose(out.mean, lora_out.mean, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out.value, lora_out.value, rtol=1e-5, atol=1e-5)
    base_out = forward(from_state_dict(export_state_dict(OpenVLAOFT(CFG, rngs=nnx.Rngs(2))), BASE_CFG), *batch)
    assert np.abs(base_out.mean - lora_out.mean).max() > 1e-3  # the adapters mattered
    merge_lora(model)  # in place: same output, B zeroed
    np.testing.assert_allclose(forward(model, *batch).mean, lora_out.mean, rtol=1e-5, atol=1e-5)
    assert float(jnp.abs(model.projector.fc1.lora_b[...]).max()) == 0.0


def test_remat_and_bf16_compute_keep_outputs(lora_model, batch):
    state = export_state_dict(lora_model)
    ref = forward(from_state_dict(state, CFG), *batch)
    remat = forward(from_state_dict(state, dataclasses.replace(CFG, remat=True)), *batch)
    np.testing.assert_allclose(remat.mean, ref.mean, rtol=1e-6, atol=1e-6)
    bf16_cfg = dataclasses.replace(CFG, dtype="bfloat16", base_dtype="bfloat16")
    bf16_model = from_state_dict(state, bf16_cfg)
    assert bf16_model.language_model.layers[0].q_proj.kernel[...].dtype == jnp.bfloat16
    assert bf16_model.language_model.layers[0].q_proj.lora_a[...].dtype == jnp.float32
    assert bf16_model.action_head.fc1.kernel[...].dtype == jnp.float32
    bf16 = forward(bf16_model, *batch)
    assert bf16.mean.dtype == jnp.float32
    assert np.abs(bf16.mean - ref.mean).max() < 0.1 * (np.abs(ref.mean).max() + 1)


@pytest.mark.parametrize("detach", [True, False])
def test_value_loss_trains_the_trunk_only_when_not_detached(batch, detach):
    cfg = dataclasses.replace(CFG, value_detach=detach)
    model = OpenVLAOFT(cfg, rngs=nnx.Rngs(4))
    graphdef, trainable, frozen = nnx.split(model, model.trainable_filter(), ...)

    def value_loss(trainable):
        return jnp.mean(nnx.merge(graphdef, trainable, frozen)(*batch).value ** 2)

    grads = dict(jax.tree_util.tree_flatten_with_path(nnx.to_pure_dict(jax.grad(value_loss)(trainable)))[0])
    norms = {jax.tree_util.keystr(k): float(jnp.abs(v).max()) for k, v in grads.items()}
    assert norms["['value_head']['fc2']['kernel']"] > 0
    trunk = norms["['language_model']['layers'][0]['v_proj']['lora_b']"]
    assert (trunk == 0) if detach else (trunk > 0)
