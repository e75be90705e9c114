"""Tanh-Gaussian chunk distribution vs torch.distributions; model output contract; bad inputs; FLOPs."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from policies import OpenVLAOFT, distribution, get_config, prompts
from policies.flops import forward_flops_per_sample
from policies.tokenizer import build_word_tokenizer, tokenizer_for

torch = pytest.importorskip("torch")
CFG = get_config("tiny", llm={"layers": 1}, dino={"depth": 2}, siglip={"depth": 2})


def torch_tanh_normal(mean, log_std):
    base = torch.distributions.Normal(
        torch.tensor(np.asarray(mean), dtype=torch.float64),
        torch.tensor(np.asarray(np.broadcast_to(log_std, mean.shape)), dtype=torch.float64).exp(),
    )
    return torch.distributions.TransformedDistribution(base, [torch.distributions.TanhTransform()])


@pytest.fixture(scope="module")
def params():
    rng = np.random.default_rng(0)
    mean = rng.normal(scale=1.5, size=(6, 8, 5)).astype(np.float32)
    log_std = rng.uniform(-1.5, 0.0, size=(8, 5)).astype(np.float32)
    return mean, log_std


def test_log_prob_matches_torch_transformed_normal(params):
    mean, log_std = params
    action = np.tanh(mean + np.exp(log_std) * np.random.default_rng(1).normal(size=mean.shape)) * 0.999
    ours = distribution.log_prob(jnp.asarray(mean), jnp.asarray(log_std), jnp.asarray(action, jnp.float32))
    ref = torch_tanh_normal(mean, log_std).log_prob(torch.tensor(action, dtype=torch.float64)).sum((-2, -1))
    assert ours.shape == (6,)
    np.testing.assert_allclose(ours, ref.numpy(), rtol=1e-4, atol=1e-3)


def test_sample_is_in_open_interval_and_reports_its_log_prob(params):
    mean, log_std = params
    mean = mean * 10  # drive tanh into float32 saturation
    action, logp = distribution.sample(jax.random.key(0), jnp.asarray(mean), jnp.asarray(log_std))
    assert action.shape == mean.shape and logp.shape == (6,)
    assert float(jnp.abs(action).max()) < 1.0
    assert np.all(np.isfinite(logp))
    np.testing.assert_allclose(logp, distribution.log_prob(jnp.asarray(mean), jnp.asarray(log_std), action))
    grads = jax.grad(lambda m: distribution.log_prob(m, jnp.asarray(log_std), action).sum())(jnp.asarray(mean))
    assert np.all(np.isfinite(grads))


def test_sample_distribution_matches_torch_moments():
    mean = jnp.asarray([[[0.3, -1.0]]], jnp.float32)
    log_std = jnp.asarray([[-0.5, 0.2]], jnp.float32)
    keys = jax.random.split(jax.random.key(1), 20000)
    actions, _ = jax.vmap(lambda k: distribution.sample(k, mean, log_std))(keys)
    ref = torch_tanh_normal(np.asarray(mean), np.asarray(log_std)).sample((200000,)).numpy()
    np.testing.assert_allclose(np.asarray(actions).mean(0), ref.mean(0), atol=0.02)
    np.testing.assert_allclose(np.asarray(actions).std(0), ref.std(0), atol=0.02)


def test_entropy_matches_monte_carlo(params):
    mean, log_std = params
    ours = np.asarray(distribution.entropy(jnp.asarray(mean), jnp.asarray(log_std)))
    dist = torch_tanh_normal(mean, log_std)
    torch.manual_seed(0)
    samples = dist.sample((20000,)).clamp(-1 + 1e-12, 1 - 1e-12)
    monte_carlo = -dist.log_prob(samples).sum((-2, -1)).mean(0).numpy()
    np.testing.assert_allclose(ours, monte_carlo, rtol=0.02, atol=0.5)
    # wider std -> higher entropy while the mean is near 0
    assert float(distribution.entropy(jnp.zeros((1, 8, 5)), jnp.full((8, 5), -1.0))[0]) > float(
        distribution.entropy(jnp.zeros((1, 8, 5)), jnp.full((8, 5), -2.0))[0]
    )


def test_deterministic_is_tanh_of_mean(params):
    mean, _ = params
    np.testing.assert_allclose(distribution.deterministic(jnp.asarray(mean)), np.tanh(mean), rtol=1e-6)


@pytest.fixture(scope="module")
def model():
    return OpenVLAOFT(CFG, rngs=nnx.Rngs(0))


@pytest.fixture(scope="module")
def inputs():
    tokens, mask = prompts.tokenize_instructions(build_word_tokenizer(), ["move right", "move to plate"], 20)
    images = np.zeros((2, CFG.num_images, CFG.camera_size, CFG.camera_size, 3), np.uint8)
    return jnp.asarray(images), jnp.asarray(tokens), jnp.asarray(mask), jnp.ones((2, CFG.proprio_dim))


@nnx.jit
def forward(model, *args):
    return model(*args)


def test_model_output_contract(model, inputs):
    out = forward(model, *inputs)
    assert out.mean.shape == (2, CFG.chunk, CFG.action_dim)
    assert out.log_std.shape == (CFG.chunk, CFG.action_dim)
    np.testing.assert_allclose(out.log_std, -1.2)
    assert out.value.shape == (2,)
    assert float(jnp.abs(out.value).max()) > 0
    no_value = OpenVLAOFT(dataclasses.replace(CFG, value_head=False), rngs=nnx.Rngs(0))
    assert no_value.value_head is None
    value = forward(no_value, *inputs).value
    assert value.shape == (2,) and float(jnp.abs(value).max()) == 0.0


@pytest.mark.parametrize(
    "shape,dtype,message",
    [
        ((2, 2, 24, 24, 3), np.uint8, "expects 32x32"),
        ((2, 2, 32, 32, 4), np.uint8, "3 channels"),
        ((2, 2, 32, 32, 3), np.float32, "uint8"),
        ((2, 3, 32, 32, 3), np.uint8, "num_images=2"),
        ((2, 32, 32, 3), np.uint8, "(B, n_images, H, W, 3)"),
    ],
)
def test_bad_images_raise_clear_errors(model, inputs, shape, dtype, message):
    _, tokens, mask, proprio = inputs
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        jax.eval_shape(lambda im: model(im, tokens, mask, proprio), jax.ShapeDtypeStruct(shape, dtype))


def test_bad_proprio_and_mask_raise(model, inputs):
    images, tokens, mask, _ = inputs
    with pytest.raises(ValueError, match="proprio"):
        jax.eval_shape(lambda: model(images, tokens, mask, jnp.ones((2, 7))))
    with pytest.raises(ValueError, match="token_mask"):
        jax.eval_shape(lambda: model(images, tokens, mask[:, :5], jnp.ones((2, 5))))


def test_prompt_longer_than_context_raises():
    with pytest.raises(ValueError, match="longer than the context max_len=8"):
        prompts.tokenize_instructions(build_word_tokenizer(), ["move to baseball"], max_len=8)


def test_prompt_format_and_marker():
    tokenizer = build_word_tokenizer()
    assert prompts.build_prompt("Move Left") == "In: What action should the robot take to move left?\nOut:"
    tokens, mask = prompts.tokenize_instructions(tokenizer, ["move left"], 24)
    ids = tokens[0][mask[0]]
    assert ids[0] == tokenizer.bos_token_id and ids[-1] == tokenizer.convert_tokens_to_ids("▁")
    assert tokenizer.decode(ids[1:-1]).split() == "in : what action should the robot take to move left ? out :".split()
    assert np.all(tokens[0][~mask[0]] == tokenizer.pad_token_id)


def test_unknown_config_name_lists_valid_names():
    with pytest.raises(ValueError, match="valid names: tiny, small, openvla-7b"):
        get_config("huge")
    with pytest.raises(ValueError, match="unknown PolicyConfig field"):
        get_config("tiny", widht=3)
    assert get_config("tiny", llm={"layers": 3}).llm.layers == 3
    with pytest.raises(ValueError, match="dtype='float64'"):
        get_config("tiny", dtype="float64")


def test_tokenizer_for_matches_config():
    tokenizer = tokenizer_for(get_config("small"))
    assert tokenizer.bos_token_id == CFG.bos_id and tokenizer.pad_token_id == CFG.pad_id
    assert max(tokenizer.get_vocab().values()) < CFG.llm.vocab_size
    with pytest.raises(ValueError, match="load_tokenizer"):
        tokenizer_for(get_config("openvla-7b"))


def test_small_config_forward_shapes_with_three_images():
    cfg = get_config("small", num_images=3)
    abstract = nnx.eval_shape(lambda: OpenVLAOFT(cfg, rngs=nnx.Rngs(0)))
    graphdef, state = nnx.split(abstract)
    spec = jax.ShapeDtypeStruct
    out = jax.eval_shape(
        lambda s, *a: nnx.merge(graphdef, s)(*a),
        state,
        spec((3, 3, 64, 64, 3), jnp.uint8),
        spec((3, 24), jnp.int32),
        spec((3, 24), bool),
        spec((3, 5), jnp.float32),
    )
    assert out.mean.shape == (3, cfg.chunk, cfg.action_dim)
    # from scratch: every weight trains
    assert len(jax.tree.leaves(nnx.state(abstract, abstract.trainable_filter()))) == len(
        jax.tree.leaves(nnx.state(abstract, nnx.Param))
    )


def test_flops_match_xla_cost_analysis(inputs):
    cfg = dataclasses.replace(CFG, lora_rank=0)
    graphdef, state = nnx.split(OpenVLAOFT(cfg, rngs=nnx.Rngs(0)))
    images, tokens, mask, proprio = (x[:1] for x in inputs)
    compiled = jax.jit(lambda s, *a: nnx.merge(graphdef, s)(*a)).lower(state, images, tokens, mask, proprio).compile()
    xla = compiled.cost_analysis()
    xla = xla[0] if isinstance(xla, (list, tuple)) else xla
    ours = forward_flops_per_sample(cfg, tokens.shape[1])
    # XLA also counts elementwise work (norms, softmax, GELU), so it sits a little above the matmul count
    assert 0.8 < ours / xla["flops"] <= 1.0
    big = forward_flops_per_sample(get_config("openvla-7b"), 20)
    assert 7e12 < big < 1e13  # ~2 * 7.5e9 params * ~570 tokens


def test_asymmetric_critic_and_auxiliary_head_stay_out_of_the_actions(inputs):
    """critic_dim: the value head reads simulator state, the action mean never does (no leak of privileged
    state into the actor). aux_dim: the auxiliary head's loss reaches the vision towers (it shapes the trunk),
    while a detached value head's loss does not."""
    cfg = dataclasses.replace(CFG, critic_dim=6, aux_dim=3, train_base=True)
    net = OpenVLAOFT(cfg, rngs=nnx.Rngs(1))
    images = jnp.asarray(np.random.default_rng(0).integers(0, 255, inputs[0].shape, dtype=np.uint8))
    args = (images,) + tuple(inputs[1:])
    critic_a, critic_b = jnp.zeros((2, 6)), jnp.full((2, 6), 0.5)
    out_a, out_b = forward(net, *args, critic_a), forward(net, *args, critic_b)
    np.testing.assert_array_equal(out_a.mean, out_b.mean)
    assert float(jnp.abs(out_a.value - out_b.value).max()) > 1e-4
    assert out_a.aux.shape == (2, 3)
    with pytest.raises(ValueError, match="critic_obs"):
        forward(net, *args)

    graphdef, state = nnx.split(net)

    def patch_grad(loss_of):
        def loss(state):
            return loss_of(nnx.merge(graphdef, state)(*args, critic_a))

        grads = nnx.to_pure_dict(jax.grad(loss)(state))
        return float(jnp.abs(grads["vision_backbone"]["featurizer"]["patch_embed"]["kernel"]).sum())

    assert patch_grad(lambda out: jnp.sum(out.aux**2)) > 0
    assert patch_grad(lambda out: jnp.sum(out.value**2)) == 0.0
    with pytest.raises(ValueError, match="critic_dim=6 needs value_head"):
        dataclasses.replace(CFG, critic_dim=6, value_head=False)


def test_aux_to_action_feeds_the_prediction_to_the_actions_but_not_their_gradient_to_it(inputs):
    """aux_to_action: the action mean reads the auxiliary prediction (a different prediction moves the mean; without
    the option it does not), and the actions' gradient stops at the prediction, so only the auxiliary loss trains
    the head that makes it (its to_action Linear learns from the actions)."""
    args = tuple(inputs[:3]) + (inputs[3],)

    def mean_shift_and_grads(aux_to_action):
        cfg = dataclasses.replace(CFG, aux_dim=3, aux_to_action=aux_to_action)
        net = OpenVLAOFT(cfg, rngs=nnx.Rngs(2))
        graphdef, state = nnx.split(net)
        before = nnx.merge(graphdef, state)(*args).mean
        pure = nnx.to_pure_dict(state)
        pure["aux_head"]["fc2"]["bias"] = pure["aux_head"]["fc2"]["bias"] + 1.0
        bumped = nnx.clone(state)
        nnx.replace_by_pure_dict(bumped, pure)
        after = nnx.merge(graphdef, bumped)(*args).mean

        def action_loss(state):
            return jnp.sum(nnx.merge(graphdef, state)(*args).mean)

        grads = nnx.to_pure_dict(jax.grad(action_loss)(state))["aux_head"]
        return float(jnp.abs(after - before).max()), grads

    shift, grads = mean_shift_and_grads(True)
    assert shift > 1e-6
    assert float(jnp.abs(grads["fc1"]["kernel"]).sum()) == 0.0  # stop-gradient: PPO leaves the predictor alone
    assert float(jnp.abs(grads["to_action"]["kernel"]).sum()) > 0
    shift_off, _ = mean_shift_and_grads(False)
    assert shift_off == 0.0
    with pytest.raises(ValueError, match="aux_to_action needs aux_dim"):
        dataclasses.replace(CFG, aux_to_action=True)
