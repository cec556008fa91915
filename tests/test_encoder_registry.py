"""The encoder registry (issue 27): every family loads a checkpoint written in its official layout (random
weights, the real key names, shapes and wrapper keys, at tiny widths so the tests stay fast) and gives
the features of an independent forward on the same weights: timm's own model, or for CLIP and DINOv2 the
official network written out here from its key names. The kit's ViT maps onto timm's VisionTransformer
exactly, both ways. Bad files are named."""
from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

import spa_lite
from spa_lite.model.encoder import IMAGENET_MEAN, IMAGENET_STD, build_encoder
from spa_lite.model.external import CLIP_MEAN, CLIP_STD
from spa_lite.model.registry import FAMILIES, load_encoder, method_name, parse
from spa_lite.model.timm_compat import import_timm

timm = import_timm()
from timm.models.vision_transformer import VisionTransformer  # noqa: E402

D, DEPTH, P = 64, 2, 16  # width 64 → one head, as the loaders infer (heads = width / 64)


def _norm(x, mean=IMAGENET_MEAN, std=IMAGENET_STD):
    return (x - torch.tensor(mean).view(1, 3, 1, 1)) / torch.tensor(std).view(1, 3, 1, 1)


def _randomize(model: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """Every parameter random (LayerNorms and LayerScales included), so a mis-mapped key shows."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.2)
    return model.eval()


def _images(size: int, n: int = 2) -> torch.Tensor:
    return torch.rand(n, 3, size, size, generator=torch.Generator().manual_seed(1))


def _tiny_vit(img: int = 32, **kw) -> VisionTransformer:
    return _randomize(VisionTransformer(img_size=img, patch_size=P, embed_dim=D, depth=DEPTH, num_heads=1,
                                        num_classes=0, dynamic_img_size=True, **kw))


def _same(got: dict, cls: torch.Tensor, patches: torch.Tensor, atol: float = 1e-5) -> None:
    assert got["cls"].shape == cls.shape and got["patch_tokens"].shape == patches.shape
    assert torch.allclose(got["cls"], cls, atol=atol), (got["cls"] - cls).abs().max()
    assert torch.allclose(got["patch_tokens"], patches, atol=atol), (got["patch_tokens"] - patches).abs().max()


def _timm_features(model, x, mean=IMAGENET_MEAN, std=IMAGENET_STD):
    tok = model.forward_features(_norm(x, mean, std))
    return tok[:, 0], tok[:, model.num_prefix_tokens:]


# ----------------------------------------------------------------------------- the kit's ViT and timm
def test_the_kits_vit_is_timms_vision_transformer_both_ways():
    from spa_lite.model.timm_keys import from_timm_state_dict, timm_kwargs, timm_vit, to_timm_state_dict

    enc = spa_lite.load_encoder("zoo:spa-tiny-2k")
    x = _images(64, 3)
    ours = enc.forward_features(x)
    tm = timm_vit(enc)
    cls, patches = _timm_features(tm, x)
    _same(ours, cls, patches, atol=0)  # the same network: bit-identical
    # into plain timm.create_model (a named architecture at the kit's shape), then back
    plain = timm.create_model("vit_tiny_patch16_224", pretrained=False, **{k: v for k, v in timm_kwargs(enc.config).items()
                                                                          if k not in ("qkv_bias", "class_token")})
    plain.load_state_dict(to_timm_state_dict(enc), strict=True)
    _same(ours, *_timm_features(plain.eval(), x), atol=0)
    back = from_timm_state_dict(plain.state_dict(), enc.config)
    for k, v in enc.state_dict().items():
        assert k == "mask_token" or torch.equal(back[k], v), k
    with pytest.raises(ValueError, match="is not the fixed sin-cos embedding"):
        bad = dict(plain.state_dict())
        bad["pos_embed"] = bad["pos_embed"] + 1
        from_timm_state_dict(bad, enc.config)


def test_a_zoo_release_exports_to_timm_and_loads_back_through_the_mae_family(tmp_path):
    from safetensors import safe_open

    from spa_lite import zoo

    out = zoo.export_timm("sup-depth-5k", tmp_path / "sup-depth-5k.safetensors")
    meta = safe_open(str(out), "pt").metadata()
    assert meta["release"] == "sup-depth-5k" and meta["release_sha256"] == zoo.read_card("sup-depth-5k")["sha256"]
    a, b = spa_lite.load_encoder("zoo:sup-depth-5k"), load_encoder(f"mae:{out}")
    x = _images(64)
    _same(b.forward_features(x), *a.forward_features(x).values(), atol=0)
    assert b.config.patch_size == 8 and b.embed_dim == 192


# ----------------------------------------------------------------------------- official layouts
def test_spa_release_in_safetensors_and_ckpt(tmp_path):
    from safetensors.torch import save_file

    ref = _tiny_vit()
    junk = {"decoder_embed.weight": torch.zeros(8, D), "mask_token": torch.zeros(1, 1, 8),
            "readout_project.0.weight": torch.zeros(8, 16), "upsample.0.conv.weight": torch.zeros(4, 8, 1, 1)}
    full = {f"model.img_backbone.{k}": v.clone() for k, v in {**ref.state_dict(), **junk}.items()}
    full["model.head.weight"] = torch.zeros(3, 3)  # the SPA model's other parts
    save_file(full, str(tmp_path / "spa-b.safetensors"))
    torch.save({"state_dict": full, "epoch": 3}, tmp_path / "spa-b.ckpt")
    for f in ("spa-b.safetensors", "spa-b.ckpt"):
        enc = load_encoder(f"spa:{tmp_path / f}")
        assert enc.config.img_size == 224 and enc.config.patch_size == P and enc.embed_dim == D
        x = _images(enc.config.img_size)
        _same(enc.forward_features(x), *_timm_features(ref, x))
    assert method_name(f"spa:{tmp_path / 'spa-b.safetensors'}") == "spa-spa-b"


@pytest.mark.parametrize("family", ["mae", "vc1"])
def test_mae_and_vc1_checkpoints(tmp_path, family):
    ref = _tiny_vit()
    sd = {**ref.state_dict(), "mask_token": torch.zeros(1, 1, 32), "decoder_embed.weight": torch.zeros(32, D),
          "decoder_pos_embed": torch.zeros(1, 5, 32), "decoder_blocks.0.norm1.weight": torch.ones(32)}
    torch.save({"model": sd, "args": {"epochs": 1}}, tmp_path / f"{family}.pth")
    enc = load_encoder(f"{family}:{tmp_path / f'{family}.pth'}")
    x = _images(enc.config.img_size)
    _same(enc.forward_features(x), *_timm_features(ref, x))


def _dinov2_official(regs: int, grid: int = 2, p: int = 14, seed: int = 0) -> dict:
    """A DINOv2 hub state dict by its real key names (pos_embed holds the [CLS] position)."""
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g) * 0.2  # noqa: E731
    sd = {"cls_token": r(1, 1, D), "pos_embed": r(1, 1 + grid * grid, D), "mask_token": torch.zeros(1, D),
          "patch_embed.proj.weight": r(D, 3, p, p), "patch_embed.proj.bias": r(D),
          "norm.weight": 1 + r(D), "norm.bias": r(D)}
    if regs:
        sd["register_tokens"] = r(1, regs, D)
    for i in range(DEPTH):
        b = f"blocks.{i}."
        sd.update({b + "norm1.weight": 1 + r(D), b + "norm1.bias": r(D), b + "attn.qkv.weight": r(3 * D, D),
                   b + "attn.qkv.bias": r(3 * D), b + "attn.proj.weight": r(D, D), b + "attn.proj.bias": r(D),
                   b + "ls1.gamma": r(D), b + "norm2.weight": 1 + r(D), b + "norm2.bias": r(D),
                   b + "mlp.fc1.weight": r(4 * D, D), b + "mlp.fc1.bias": r(4 * D), b + "mlp.fc2.weight": r(D, 4 * D),
                   b + "mlp.fc2.bias": r(D), b + "ls2.gamma": r(D)})
    return sd


def _dinov2_forward(sd: dict, x: torch.Tensor, regs: int) -> tuple[torch.Tensor, torch.Tensor]:
    """DINOv2's forward at its native grid, from the key names (prepare_tokens_with_masks, blocks, norm)."""
    t = F.conv2d(x, sd["patch_embed.proj.weight"], sd["patch_embed.proj.bias"], stride=14).flatten(2).transpose(1, 2)
    t = torch.cat([sd["cls_token"].expand(len(x), -1, -1), t], 1) + sd["pos_embed"]
    if regs:
        t = torch.cat([t[:, :1], sd["register_tokens"].expand(len(x), -1, -1), t[:, 1:]], 1)
    for i in range(DEPTH):
        b = f"blocks.{i}."
        h = F.layer_norm(t, (D,), sd[b + "norm1.weight"], sd[b + "norm1.bias"], 1e-6)
        qkv = F.linear(h, sd[b + "attn.qkv.weight"], sd[b + "attn.qkv.bias"])
        q, k, v = qkv.chunk(3, dim=-1)
        a = torch.softmax(q @ k.transpose(1, 2) / math.sqrt(D), -1) @ v
        t = t + sd[b + "ls1.gamma"] * F.linear(a, sd[b + "attn.proj.weight"], sd[b + "attn.proj.bias"])
        h = F.layer_norm(t, (D,), sd[b + "norm2.weight"], sd[b + "norm2.bias"], 1e-6)
        h = F.linear(F.gelu(F.linear(h, sd[b + "mlp.fc1.weight"], sd[b + "mlp.fc1.bias"])), sd[b + "mlp.fc2.weight"],
                     sd[b + "mlp.fc2.bias"])
        t = t + sd[b + "ls2.gamma"] * h
    t = F.layer_norm(t, (D,), sd["norm.weight"], sd["norm.bias"], 1e-6)
    return t[:, 0], t[:, 1 + regs:]


@pytest.mark.parametrize("regs", [0, 4])
def test_dinov2_hub_weights_with_and_without_registers(tmp_path, regs):
    sd = _dinov2_official(regs)
    torch.save(sd, tmp_path / "dinov2.pth")
    enc = load_encoder(f"dinov2:{tmp_path / 'dinov2.pth'}")
    assert enc.config.patch_size == 14 and enc.config.img_size % 14 == 0
    x = _images(28)  # the checkpoint's native grid (2 x 2): no position resampling on either side
    _same(enc.forward_features(x), *_dinov2_forward(sd, _norm(x), regs), atol=1e-4)
    assert enc.forward_features(_images(enc.config.img_size))["patch_tokens"].shape[1] == (enc.config.img_size // 14) ** 2


def _clip_official(grid: int = 2, out_dim: int = 32, seed: int = 0) -> dict:
    """OpenAI CLIP's image tower by its real key names (with a text tower key that must be ignored)."""
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g) * 0.2  # noqa: E731
    v = "visual."
    sd = {v + "conv1.weight": r(D, 3, P, P), v + "class_embedding": r(D), v + "positional_embedding": r(1 + grid * grid, D),
          v + "ln_pre.weight": 1 + r(D), v + "ln_pre.bias": r(D), v + "ln_post.weight": 1 + r(D),
          v + "ln_post.bias": r(D), v + "proj": r(D, out_dim), "token_embedding.weight": r(10, out_dim),
          "logit_scale": torch.tensor(4.6)}
    for i in range(DEPTH):
        b = f"{v}transformer.resblocks.{i}."
        sd.update({b + "ln_1.weight": 1 + r(D), b + "ln_1.bias": r(D), b + "attn.in_proj_weight": r(3 * D, D),
                   b + "attn.in_proj_bias": r(3 * D), b + "attn.out_proj.weight": r(D, D), b + "attn.out_proj.bias": r(D),
                   b + "ln_2.weight": 1 + r(D), b + "ln_2.bias": r(D), b + "mlp.c_fc.weight": r(4 * D, D),
                   b + "mlp.c_fc.bias": r(4 * D), b + "mlp.c_proj.weight": r(D, 4 * D), b + "mlp.c_proj.bias": r(D)})
    return sd


def _clip_forward(sd: dict, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """OpenAI CLIP's VisionTransformer.forward up to ln_post (before the projection), QuickGELU."""
    v = "visual."
    t = F.conv2d(x, sd[v + "conv1.weight"], stride=P).flatten(2).transpose(1, 2)
    t = torch.cat([sd[v + "class_embedding"].expand(len(x), 1, -1), t], 1) + sd[v + "positional_embedding"]
    t = F.layer_norm(t, (D,), sd[v + "ln_pre.weight"], sd[v + "ln_pre.bias"], 1e-5)
    for i in range(DEPTH):
        b = f"{v}transformer.resblocks.{i}."
        h = F.layer_norm(t, (D,), sd[b + "ln_1.weight"], sd[b + "ln_1.bias"], 1e-5)
        q, k, w = F.linear(h, sd[b + "attn.in_proj_weight"], sd[b + "attn.in_proj_bias"]).chunk(3, -1)
        a = torch.softmax(q @ k.transpose(1, 2) / math.sqrt(D), -1) @ w
        t = t + F.linear(a, sd[b + "attn.out_proj.weight"], sd[b + "attn.out_proj.bias"])
        h = F.layer_norm(t, (D,), sd[b + "ln_2.weight"], sd[b + "ln_2.bias"], 1e-5)
        h = F.linear(h, sd[b + "mlp.c_fc.weight"], sd[b + "mlp.c_fc.bias"])
        t = t + F.linear(h * torch.sigmoid(1.702 * h), sd[b + "mlp.c_proj.weight"], sd[b + "mlp.c_proj.bias"])
    t = F.layer_norm(t, (D,), sd[v + "ln_post.weight"], sd[v + "ln_post.bias"], 1e-5)
    return t[:, 0], t[:, 1:]


def test_openai_clip_image_tower(tmp_path):
    sd = _clip_official()
    torch.save(sd, tmp_path / "ViT-B-16.pt")
    enc = load_encoder(f"clip:{tmp_path / 'ViT-B-16.pt'}")
    x = _images(32)  # native grid
    _same(enc.forward_features(x), *_clip_forward(sd, _norm(x, CLIP_MEAN, CLIP_STD)), atol=1e-4)
    assert enc.contract.mean == CLIP_MEAN and enc.config.img_size == 224


@pytest.mark.parametrize("family,layout", [("r3m", "r3m"), ("resnet50", "bare")])
def test_resnets_r3m_and_resnet50(tmp_path, family, layout):
    name = "resnet18" if family == "r3m" else "resnet50"
    ref = _randomize(timm.create_model(name, pretrained=False, num_classes=0))
    for m in ref.modules():  # running statistics are state too
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 1.5)
    sd = ref.state_dict()
    if layout == "r3m":
        blob = {"r3m": {**{f"module.convnet.{k}": v for k, v in sd.items()}, "module.lang_enc.w": torch.zeros(2),
                        "module.lang_rew.0.weight": torch.zeros(2, 2)}}
    else:
        blob = {**sd, "fc.weight": torch.zeros(10, 2048), "fc.bias": torch.zeros(10)}
    torch.save(blob, tmp_path / "w.pt")
    enc = load_encoder(f"{family}:{tmp_path / 'w.pt'}")
    assert enc.config.patch_size == 32 and enc.config.model_name == name
    x = _images(64)
    f = ref.forward_features(_norm(x))
    _same(enc.forward_features(x), f.mean((2, 3)), f.flatten(2).transpose(1, 2), atol=1e-4)


def test_timm_family_random_offline_and_from_a_file(tmp_path):
    enc = load_encoder("timm:vit_tiny_patch16_224")  # random init, nothing fetched
    out = enc.forward_features(_images(64))
    assert out["cls"].shape == (2, 192) and out["patch_tokens"].shape == (2, 16, 192)
    ref = _randomize(timm.create_model("vit_tiny_patch16_224", pretrained=False, num_classes=10))
    torch.save({"state_dict": ref.state_dict()}, tmp_path / "w.pth")  # head keys included: dropped
    enc = load_encoder(f"timm:vit_tiny_patch16_224@{tmp_path / 'w.pth'}")
    x = _images(224)
    _same(enc.forward_features(x), *_timm_features(ref, x, enc.contract.mean, enc.contract.std), atol=1e-5)
    assert method_name(f"timm:vit_tiny_patch16_224@{tmp_path / 'w.pth'}@grid:2") == "timm-vit_tiny_patch16_224-w@grid2"


# ----------------------------------------------------------------------------- bad files, named
def test_bad_files_are_named(tmp_path):
    ref = _tiny_vit()
    sd = ref.state_dict()
    torch.save({"model": {k: v for k, v in sd.items() if k != "norm.weight"} | {"extra.w": torch.zeros(1)}},
               tmp_path / "keys.pth")
    with pytest.raises(ValueError, match=r"missing keys \['norm.weight'\], unexpected keys \['extra.w'\]"):
        load_encoder(f"mae:{tmp_path / 'keys.pth'}")
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7), "bn1.weight": torch.ones(64)}, tmp_path / "resnet.pt")
    with pytest.raises(ValueError, match=r"\(spa\): no 'patch_embed.proj.weight' / 'pos_embed': not a ViT in timm's "
                                         r"layout \(keys start \['bn1.weight', 'conv1.weight'\]"):
        load_encoder(f"spa:{tmp_path / 'resnet.pt'}")  # a ResNet handed to a ViT family
    torch.save({"r3m": [1, 2]}, tmp_path / "r3m.pt")
    with pytest.raises(ValueError, match=r"\(r3m\): not a state dict of tensors \(non-tensors at \['r3m'\]\)"):
        load_encoder(f"r3m:{tmp_path / 'r3m.pt'}")
    with pytest.raises(ValueError, match=r"blocks per stage \(0, 0, 0, 0\) are no ResNet"):
        load_encoder(f"r3m:{tmp_path / 'keys.pth'}")
    with pytest.raises(ValueError, match="is not a file"):
        load_encoder(f"dinov2:{tmp_path / 'missing.pth'}")
    with pytest.raises(ValueError, match="'nope_model' is not a timm model name"):
        load_encoder("timm:nope_model")
    with pytest.raises(ValueError, match="family 'vitb' is not one; allowed: "):
        parse("vitb:x.pth")
    with pytest.raises(ValueError, match="names no spa body"):
        parse("spa:")


def test_every_family_refuses_a_code_running_pickle(tmp_path):
    import pathlib

    class Payload:
        def __reduce__(self):
            return (pathlib.Path.touch, (tmp_path / "PWNED",))

    torch.save({"model": {"w": Payload()}}, tmp_path / "evil.pt")
    run = tmp_path / "run"  # decoded: takes a run folder; its checkpoint is the file
    run.mkdir()
    (run / "config.json").write_text('{"method": "sup", "model": {"target": "state"}}')
    torch.save({"model": {"w": Payload()}}, run / "checkpoint.pt")
    for fam in [f for f in FAMILIES if f and FAMILIES[f].takes_file]:
        spec = {"timm": f"timm:vit_tiny_patch16_224@{tmp_path / 'evil.pt'}", "decoded": f"decoded:{run}"}.get(
            fam, f"{fam}:{tmp_path / 'evil.pt'}")
        with pytest.raises(ValueError, match="is refused"):
            load_encoder(spec)
    assert not (tmp_path / "PWNED").exists()


def test_registry_parses_every_spec_once():
    assert parse("zoo:mae-tiny-5k@grid:2").readout == "grid:2" and parse("zoo:mae-tiny-5k@grid:2").body == "mae-tiny-5k"
    assert parse("runs/spa_tiny").family.prefix == "" and parse("random:tiny:3").family.prefix == "random"
    assert parse("timm:vit_small_patch16_224@w.pth").file == "w.pth"
    assert [method_name(s) for s in ("random:tiny", "random:tiny:1", "zoo:x", "runs/a/run", "control:pixels8")] == \
        ["random-tiny", "random-tiny-1", "zoo-x", "a", "control-pixels8"]
    assert isinstance(load_encoder("random:tiny"), type(build_encoder("tiny")))


# ----------------------------------------------------------------------------- the instruments take any spec
def test_the_pose_probe_runs_a_timm_spec_at_its_own_input_size(tmp_path):
    from spa_lite.probe import ProbeConfig, run_probe
    from spa_lite.probe.synthetic import SyntheticViews

    views = (SyntheticViews(scenes=8, views=2, size=32), SyntheticViews(scenes=4, views=2, size=32, seed=1))
    res = run_probe("timm:vit_tiny_patch16_224", views, tmp_path / "p", seeds=1, cfg=ProbeConfig(epochs=1),
                    protocol="paper", n_boot=100, progress=False)
    assert res["params"]["image_size"] == 224 and res["params"]["feature_dim"] == 2 * 192  # a pair: both views


def test_the_embodied_evaluation_renders_at_the_encoders_size_and_reads_its_readout():
    from spa_lite.embodied.controls import load_feature_encoder
    from spa_lite.embodied.runner import frozen_encoder

    enc, size, fp = frozen_encoder("timm:vit_tiny_patch16_224", "cpu", None)
    assert size == 224 and fp
    grid = load_feature_encoder("timm:vit_tiny_patch16_224@grid:2")
    assert grid.embed_dim == 4 * 192 and grid(_images(64)).shape == (2, 4 * 192)
