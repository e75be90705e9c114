"""Float32 parity of the Flax port against transformers' PyTorch DINOv2-reg / SigLIP / Llama at tiny sizes,
with the PyTorch weights renamed into the openvla checkpoint layout and loaded through from_state_dict."""

import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from policies import get_config, prompts  # noqa: E402
from policies.configs import DINO_MEAN, DINO_STD, SIGLIP_MEAN, SIGLIP_STD  # noqa: E402
from policies.tokenizer import build_word_tokenizer  # noqa: E402
from policies.vision import preprocess  # noqa: E402
from policies.weights import from_state_dict  # noqa: E402

TOL = 1e-5


def rel_err(ours, ref):
    ours, ref = np.asarray(ours, np.float64), np.asarray(ref, np.float64)
    return float(np.max(np.abs(ours - ref)) / np.max(np.abs(ref)))


def perturb(module, scale=0.05):
    """Move every weight off its structured init (LN = 1, bias = 0, LayerScale = 1)."""
    with torch.no_grad():
        for p in module.parameters():
            p.add_(scale * torch.randn_like(p))
    return module


def np_(t):
    return t.detach().cpu().numpy().astype(np.float32)


# ---------------------------------------------------------------- torch references (tiny config)

CFG = get_config("tiny")


def torch_dino(cfg):
    vit = cfg.dino
    conf = transformers.Dinov2WithRegistersConfig(
        hidden_size=vit.width,
        num_hidden_layers=vit.depth,
        num_attention_heads=vit.heads,
        mlp_ratio=vit.mlp_dim // vit.width,
        hidden_act="gelu",
        layer_norm_eps=vit.ln_eps,
        image_size=cfg.tower_size,
        patch_size=cfg.patch_size,
        qkv_bias=True,
        num_register_tokens=vit.num_registers,
    )
    conf._attn_implementation = "eager"
    return perturb(transformers.Dinov2WithRegistersModel(conf).eval())


def torch_siglip(cfg):
    vit = cfg.siglip
    conf = transformers.SiglipVisionConfig(
        hidden_size=vit.width,
        intermediate_size=vit.mlp_dim,
        num_hidden_layers=vit.depth,
        num_attention_heads=vit.heads,
        image_size=cfg.tower_size,
        patch_size=cfg.patch_size,
        hidden_act="gelu",
        layer_norm_eps=vit.ln_eps,
        vision_use_head=False,
    )
    conf._attn_implementation = "eager"
    return perturb(transformers.SiglipVisionModel(conf).eval())


def torch_llama(cfg):
    llm = cfg.llm
    conf = transformers.LlamaConfig(
        vocab_size=llm.vocab_size,
        hidden_size=llm.hidden,
        intermediate_size=llm.mlp_dim,
        num_hidden_layers=llm.layers,
        num_attention_heads=llm.heads,
        num_key_value_heads=llm.heads,
        rms_norm_eps=llm.rms_eps,
        rope_parameters={"rope_type": "default", "rope_theta": llm.rope_theta},
        attention_bias=False,
        mlp_bias=False,
        hidden_act="silu",
    )
    conf._attn_implementation = "eager"
    return perturb(transformers.LlamaModel(conf).eval())


class TorchMLPResNetBlock(torch.nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.ffn = torch.nn.Sequential(torch.nn.LayerNorm(dim), torch.nn.Linear(dim, dim), torch.nn.ReLU())

    def forward(self, x):
        return x + self.ffn(x)


class TorchMLPResNet(torch.nn.Module):
    def __init__(self, in_dim, hidden, out_dim, blocks):
        super().__init__()
        self.layer_norm1 = torch.nn.LayerNorm(in_dim)
        self.fc1 = torch.nn.Linear(in_dim, hidden)
        self.mlp_resnet_blocks = torch.nn.ModuleList([TorchMLPResNetBlock(hidden) for _ in range(blocks)])
        self.layer_norm2 = torch.nn.LayerNorm(hidden)
        self.fc2 = torch.nn.Linear(hidden, out_dim)

    def forward(self, x):
        x = torch.relu(self.fc1(self.layer_norm1(x)))
        for block in self.mlp_resnet_blocks:
            x = block(x)
        return self.fc2(self.layer_norm2(x))


def linear_dict(prefix, linear):
    out = {f"{prefix}.weight": np_(linear.weight)}
    if linear.bias is not None:
        out[f"{prefix}.bias"] = np_(linear.bias)
    return out


def dino_state(model, prefix="vision_backbone.featurizer"):
    """HF Dinov2WithRegisters -> timm names. HF keeps a cls position; timm folds it into cls_token."""
    emb = model.embeddings
    out = {
        f"{prefix}.cls_token": np_(emb.cls_token + emb.position_embeddings[:, :1]),
        f"{prefix}.reg_token": np_(emb.register_tokens),
        f"{prefix}.pos_embed": np_(emb.position_embeddings[:, 1:]),
        **linear_dict(f"{prefix}.patch_embed.proj", emb.patch_embeddings.projection),
    }
    for i, layer in enumerate(model.encoder.layer):
        b, att = f"{prefix}.blocks.{i}", layer.attention
        out |= linear_dict(f"{b}.norm1", layer.norm1) | linear_dict(f"{b}.norm2", layer.norm2)
        out[f"{b}.attn.qkv.weight"] = np_(torch.cat([att.q_proj.weight, att.k_proj.weight, att.v_proj.weight]))
        out[f"{b}.attn.qkv.bias"] = np_(torch.cat([att.q_proj.bias, att.k_proj.bias, att.v_proj.bias]))
        out |= linear_dict(f"{b}.attn.proj", att.o_proj)
        out |= linear_dict(f"{b}.mlp.fc1", layer.mlp.fc1) | linear_dict(f"{b}.mlp.fc2", layer.mlp.fc2)
        out[f"{b}.ls1.scale_factor"] = np_(layer.layer_scale1.lambda1)
        out[f"{b}.ls2.scale_factor"] = np_(layer.layer_scale2.lambda1)
    out |= linear_dict(f"{prefix}.norm", model.layernorm)
    return out


def siglip_state(model, prefix="vision_backbone.fused_featurizer"):
    vm = model
    out = {
        f"{prefix}.pos_embed": np_(vm.embeddings.position_embedding.weight)[None],
        **linear_dict(f"{prefix}.patch_embed.proj", vm.embeddings.patch_embedding),
    }
    for i, layer in enumerate(vm.encoder.layers):
        b, att = f"{prefix}.blocks.{i}", layer.self_attn
        out |= linear_dict(f"{b}.norm1", layer.layer_norm1) | linear_dict(f"{b}.norm2", layer.layer_norm2)
        out[f"{b}.attn.qkv.weight"] = np_(torch.cat([att.q_proj.weight, att.k_proj.weight, att.v_proj.weight]))
        out[f"{b}.attn.qkv.bias"] = np_(torch.cat([att.q_proj.bias, att.k_proj.bias, att.v_proj.bias]))
        out |= linear_dict(f"{b}.attn.proj", att.out_proj)
        out |= linear_dict(f"{b}.mlp.fc1", layer.mlp.fc1) | linear_dict(f"{b}.mlp.fc2", layer.mlp.fc2)
    out |= linear_dict(f"{prefix}.norm", vm.post_layernorm)
    return out


def llama_state(model, prefix="language_model.model"):
    return {f"{prefix}.{k}": np_(v) for k, v in model.state_dict().items()}


class TorchOFT:
    """PyTorch composition of the reference modules: the OFT forward for one unpadded sample at a time."""

    def __init__(self, cfg):
        torch.manual_seed(0)
        self.cfg = cfg
        hidden = cfg.llm.hidden
        self.dino, self.siglip, self.llama = torch_dino(cfg), torch_siglip(cfg), torch_llama(cfg)
        lin = torch.nn.Linear
        self.projector = perturb(
            torch.nn.ModuleDict(
                {
                    "fc1": lin(cfg.vision_dim, cfg.projector_dim),
                    "fc2": lin(cfg.projector_dim, hidden),
                    "fc3": lin(hidden, hidden),
                }
            )
        )
        self.proprio = perturb(torch.nn.ModuleDict({"fc1": lin(cfg.proprio_dim, hidden), "fc2": lin(hidden, hidden)}))
        self.head = perturb(TorchMLPResNet(cfg.action_dim * hidden, cfg.head_hidden, cfg.action_dim, cfg.head_blocks))
        self.value = perturb(
            torch.nn.ModuleDict(
                {
                    "norm": torch.nn.LayerNorm(cfg.action_dim * hidden),
                    "fc1": lin(cfg.action_dim * hidden, cfg.head_hidden),
                    "fc2": lin(cfg.head_hidden, 1),
                }
            )
        )
        self.log_std = np.full((cfg.chunk, cfg.action_dim), -0.7, np.float32)

    def state_dict(self):
        out = dino_state(self.dino) | siglip_state(self.siglip) | llama_state(self.llama)
        for k in ("fc1", "fc2", "fc3"):
            out |= linear_dict(f"projector.{k}", self.projector[k])
        for k in ("fc1", "fc2"):
            out |= linear_dict(f"proprio_projector.{k}", self.proprio[k])
        out |= {f"action_head.model.{k}": np_(v) for k, v in self.head.state_dict().items()}
        out |= {f"value_head.{k}": np_(v) for k, v in self.value.state_dict().items()}
        out["log_std"] = self.log_std
        return out

    def features(self, pixels_uint8):
        """(N, H, W, 3) uint8 -> (N, patches, vision_dim) from block depth-2 of each tower."""
        x = torch.tensor(np.asarray(pixels_uint8), dtype=torch.float32).permute(0, 3, 1, 2) / 255.0
        norm = lambda m, s: (x - torch.tensor(m)[:, None, None]) / torch.tensor(s)[:, None, None]  # noqa: E731
        dino = self.dino(norm(DINO_MEAN, DINO_STD), output_hidden_states=True).hidden_states[self.cfg.dino.depth - 1]
        sig = self.siglip(norm(SIGLIP_MEAN, SIGLIP_STD), output_hidden_states=True).hidden_states[
            self.cfg.siglip.depth - 1
        ]
        return torch.cat([dino[:, self.cfg.dino.num_prefix_tokens :], sig], dim=-1)

    def project(self, feats):
        gelu = torch.nn.functional.gelu
        p = self.projector
        return p["fc3"](gelu(p["fc2"](gelu(p["fc1"](feats)))))

    def hidden(self, embeds):
        length = embeds.shape[1]
        mask = torch.zeros(1, 1, length, length)
        return self.llama(
            inputs_embeds=embeds, attention_mask=mask, position_ids=torch.arange(length)[None]
        ).last_hidden_state

    @torch.no_grad()
    def forward(self, images, token_ids, proprio):
        """One sample: images (n_images, H, W, 3) uint8, token_ids list (BOS ... "▁"), proprio (P,)."""
        cfg = self.cfg
        embed = self.llama.embed_tokens
        image_tokens = self.project(self.features(images)).reshape(1, -1, cfg.llm.hidden)
        prop = self.proprio["fc2"](
            torch.nn.functional.gelu(self.proprio["fc1"](torch.tensor(np.asarray(proprio), dtype=torch.float32)))
        )[None, None]
        ids = torch.tensor(token_ids)[None]
        n_act = cfg.num_action_tokens
        embeds = torch.cat(
            [
                embed(ids[:, :1]),
                image_tokens,
                prop,
                embed(ids[:, 1:]),
                torch.zeros(1, n_act, cfg.llm.hidden),
                embed(torch.tensor([[cfg.eos_id]])),
            ],
            dim=1,
        )
        h = self.hidden(embeds)[0]
        n_prefix = image_tokens.shape[1] + 1
        marker = n_prefix + len(token_ids) - 1
        actions = h[marker : marker + n_act].reshape(cfg.chunk, cfg.action_dim * cfg.llm.hidden)
        mean = self.head(actions)
        v = self.value
        value = v["fc2"](
            torch.nn.functional.gelu(v["fc1"](v["norm"](h[marker + 1 : marker + 1 + cfg.action_dim].reshape(-1))))
        )
        return np_(mean), float(value[0])


@pytest.fixture(scope="module")
def reference():
    return TorchOFT(CFG)


@pytest.fixture(scope="module")
def model(reference):
    return from_state_dict(reference.state_dict(), CFG)


@pytest.fixture(scope="module")
def images():
    return np.random.default_rng(0).integers(
        0, 256, (2, CFG.num_images, CFG.camera_size, CFG.camera_size, 3), dtype=np.uint8
    )


def test_vision_towers_depth2_features(reference, model, images):
    flat = images.reshape((-1,) + images.shape[2:])
    ref = np_(reference.features(flat))
    ours = model.vision_backbone(jnp.asarray(flat))
    assert ours.shape == (flat.shape[0], CFG.patches_per_image, CFG.vision_dim)
    dino_w = CFG.dino.width
    assert rel_err(ours[..., :dino_w], ref[..., :dino_w]) < TOL
    assert rel_err(ours[..., dino_w:], ref[..., dino_w:]) < TOL


def test_projected_image_tokens(reference, model, images):
    flat = images.reshape((-1,) + images.shape[2:])
    feats = reference.features(flat)
    ref = np_(reference.project(feats))
    ours = model.projector(jnp.asarray(np_(feats)))
    assert rel_err(ours, ref) < TOL


def test_llama_final_hidden_states_bidirectional_with_padding(reference, model):
    """Batched with key padding + valid-count positions == each sample run alone, unpadded."""
    rng = np.random.default_rng(1)
    hidden, length = CFG.llm.hidden, 12
    embeds = rng.normal(size=(2, length, hidden)).astype(np.float32)
    valid = np.ones((2, length), bool)
    valid[1, 4:7] = False  # padding in the middle, as the model lays out short prompts
    positions = np.maximum(np.cumsum(valid, 1) - 1, 0)
    ours = np.asarray(model.language_model(jnp.asarray(embeds), jnp.asarray(positions), jnp.asarray(valid)))
    for b in range(2):
        with torch.no_grad():
            ref = np_(reference.hidden(torch.tensor(embeds[b][valid[b]])[None]))[0]
        assert rel_err(ours[b][valid[b]], ref) < TOL
    # causal masking would make the first token ignore the rest; bidirectional must not
    shifted = embeds.copy()
    shifted[:, -1] += 1.0
    moved = np.asarray(model.language_model(jnp.asarray(shifted), jnp.asarray(positions), jnp.asarray(valid)))
    assert np.abs(moved[:, 0] - ours[:, 0]).max() > 1e-4


def test_full_oft_forward_matches_torch_composition(reference, model, images):
    tokenizer = build_word_tokenizer()
    instructions = ["move left", "move to baseball"]  # different prompt lengths -> padding in the batch
    tokens, mask = prompts.tokenize_instructions(tokenizer, instructions, max_len=20)
    assert mask.sum(1)[0] != mask.sum(1)[1]
    proprio = np.random.default_rng(2).normal(size=(2, CFG.proprio_dim)).astype(np.float32)
    out = model(jnp.asarray(images), jnp.asarray(tokens), jnp.asarray(mask), jnp.asarray(proprio))
    assert out.mean.shape == (2, CFG.chunk, CFG.action_dim)
    np.testing.assert_allclose(np.asarray(out.log_std), reference.log_std)
    for b in range(2):
        ids = tokens[b][mask[b]].tolist()
        ref_mean, ref_value = reference.forward(images[b], ids, proprio[b])
        assert rel_err(out.mean[b], ref_mean) < TOL
        assert abs(float(out.value[b]) - ref_value) <= TOL * max(1.0, abs(ref_value))


def test_preprocess_resize_matches_pil_bicubic():
    from PIL import Image

    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (1, 48, 48, 3), dtype=np.uint8)
    ours = np.asarray(preprocess(jnp.asarray(image), 32, (0.0,) * 3, (1.0,) * 3))[0]
    ref = np.stack(
        [
            np.asarray(
                Image.fromarray(image[0, :, :, c].astype(np.float32) / 255.0, mode="F").resize((32, 32), Image.BICUBIC)
            )
            for c in range(3)
        ],
        -1,
    )
    assert np.abs(ours - ref).max() < 2e-3
