"""Trainer parts: OneCycle values, param groups and layer decay, EMA math, sampler, augmentation."""
import math

import pytest
import torch
import torch.nn as nn

from spa_lite.model.encoder import build_encoder
from spa_lite.model.mae import MAEConfig, MAEModel
from spa_lite.train.augment import augment_batch, color_jitter
from spa_lite.configs import PRESETS
from spa_lite.train.config import TrainConfig
from spa_lite.train.ema import ModelEMA
from spa_lite.train.optim import build_optimizer, layer_id, onecycle_lr, param_groups
from spa_lite.train.sampler import ResumableBatchSampler


def _mae():
    return MAEModel(build_encoder("tiny", seed=0, img_size=32), MAEConfig())


def test_onecycle_values_at_known_steps():
    cfg = TrainConfig(steps=100, lr=1e-3, pct_start=0.05, div_factor=100, final_div_factor=1000)
    opt, sched = build_optimizer(_mae(), cfg)
    lrs = []
    for _ in range(cfg.steps):
        lrs.append(max(sched.get_last_lr()))
        opt.step()
        sched.step()
    assert lrs[0] == pytest.approx(1e-5)  # lr / div_factor
    assert lrs[4] == pytest.approx(1e-3)  # peak at pct_start * steps - 1
    assert lrs[99] == pytest.approx(1e-8)  # lr / div / final_div
    assert lrs[2] == pytest.approx(1e-5 + (1e-3 - 1e-5) / 2)  # half-way up the cosine
    for s in (1, 3, 10, 40, 77):
        assert lrs[s] == pytest.approx(onecycle_lr(s, 100, 1e-3, 0.05, 100, 1000), rel=1e-9)
    assert all(a >= b for a, b in zip(lrs[4:], lrs[5:]))  # monotone decay after the peak


def test_onecycle_with_one_warmup_step_does_not_divide_by_zero():
    opt, sched = build_optimizer(_mae(), TrainConfig(steps=20, pct_start=0.05, lr=1e-3))  # 0.05 * 20 = 1
    lrs = []
    for _ in range(20):
        lrs.append(max(sched.get_last_lr()))
        opt.step()
        sched.step()
    assert lrs[0] == pytest.approx(1e-5) and lrs[1] == pytest.approx(1e-3, rel=0.01)  # one warm-up step
    assert lrs[-1] == pytest.approx(1e-8, rel=1e-4)


def test_param_groups_no_decay_on_norms_biases_tokens():
    m = _mae()
    groups = param_groups(m, weight_decay=0.04)
    names = [n for g in groups for n in g["names"]]
    assert sorted(names) == sorted(n for n, _ in m.named_parameters())  # each exactly once
    wd = {n: g["weight_decay"] for g in groups for n in g["names"]}
    assert wd["encoder.cls_token"] == 0 and wd["encoder.mask_token"] == 0
    assert wd["encoder.blocks.0.norm1.weight"] == 0 and wd["encoder.blocks.0.attn.qkv.bias"] == 0
    assert wd["encoder.blocks.0.attn.qkv.weight"] == 0.04 and wd["decoder_pred.weight"] == 0.04
    assert all(g["lr_scale"] == 1.0 for g in groups)
    from spa_lite.train.optim import no_weight_decay

    assert no_weight_decay("volume.query", torch.zeros(4, 2, 2, 2))  # learned voxel queries: no decay
    assert not no_weight_decay("volume.query_proj.weight", torch.zeros(4, 4))


def test_layer_decay_groups():
    m = _mae()
    depth = m.encoder.config.depth  # 6
    groups = param_groups(m, weight_decay=0.04, layer_decay=0.5)
    scale = {n: g["lr_scale"] for g in groups for n in g["names"]}
    assert scale["encoder.patch_embed.weight"] == pytest.approx(0.5 ** (depth + 1))
    assert scale["encoder.cls_token"] == pytest.approx(0.5 ** (depth + 1))
    assert scale["encoder.blocks.0.mlp.0.weight"] == pytest.approx(0.5 ** depth)
    assert scale["encoder.blocks.5.mlp.0.weight"] == pytest.approx(0.5)
    assert scale["encoder.norm.weight"] == 1.0 and scale["decoder_pred.weight"] == 1.0
    assert layer_id("encoder.blocks.11.attn.qkv.weight", 12) == 12
    opt, _ = build_optimizer(m, TrainConfig(steps=100, lr=1e-3, layer_decay=0.5))
    lr_of = {id(p): g["lr"] for g in opt.param_groups for p in g["params"]}
    # OneCycle starts each group at its own max_lr / div_factor
    assert lr_of[id(m.encoder.patch_embed.weight)] == pytest.approx(1e-3 * 0.5 ** 7 / 100)
    assert lr_of[id(m.decoder_pred.weight)] == pytest.approx(1e-3 / 100)


def test_ema_math():
    net = nn.Linear(1, 1, bias=False)
    net.register_buffer("stat", torch.zeros(1))
    with torch.no_grad():
        net.weight.fill_(1.0)
    ema = ModelEMA(net, decay=0.9, warmup=False)
    for value, expected in [(3.0, 0.9 * 1 + 0.1 * 3), (5.0, 0.9 * 1.2 + 0.1 * 5)]:
        with torch.no_grad():
            net.weight.fill_(value)
            net.stat.fill_(value)
        ema.update(net)
        assert ema.module.weight.item() == pytest.approx(expected)
        assert ema.module.stat.item() == value  # buffers are copied
    warm = ModelEMA(nn.Linear(1, 1, bias=False), decay=0.999, warmup=True)
    with torch.no_grad():
        warm.module.weight.fill_(1.0)
    assert warm.current_decay() == pytest.approx(0.1)  # (1 + 0) / (10 + 0)
    src = nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        src.weight.fill_(3.0)
    warm.update(src)
    assert warm.module.weight.item() == pytest.approx(0.1 * 1 + 0.9 * 3)
    assert warm.current_decay() == pytest.approx(2 / 11)
    assert not any(p.requires_grad for p in warm.parameters())


def test_sampler_resume_and_ranks():
    full = ResumableBatchSampler(5, 2, seed=3)
    it = iter(full)
    stream = [next(it) for _ in range(8)]  # crosses epoch boundaries
    later = iter(ResumableBatchSampler(5, 2, seed=3, start_batch=5))
    assert [next(later) for _ in range(3)] == stream[5:]
    flat = sum(stream, [])
    assert sorted(flat[:5]) == list(range(5)) and sorted(flat[5:10]) == list(range(5))  # epochs are permutations
    r0 = next(iter(ResumableBatchSampler(6, 3, seed=0, rank=0, world_size=2)))
    r1 = next(iter(ResumableBatchSampler(6, 3, seed=0, rank=1, world_size=2)))
    assert sorted(r0 + r1) == list(range(6))  # ranks split an epoch


def test_color_jitter_properties():
    g = torch.Generator().manual_seed(0)
    img = torch.rand(16, 3, 8, 8)
    assert torch.equal(color_jitter(img, 0.0, g), img)
    out1 = color_jitter(img, 1.0, torch.Generator().manual_seed(1))
    out2 = color_jitter(img, 1.0, torch.Generator().manual_seed(1))
    assert torch.equal(out1, out2)  # a generator state fixes the jitter
    assert out1.min() >= 0 and out1.max() <= 1
    assert ((out1 - img).abs().flatten(1).max(1).values > 1e-3).all()  # every image changed
    half = color_jitter(img, 0.5, torch.Generator().manual_seed(2))
    changed = (half - img).abs().flatten(1).max(1).values > 0
    assert 0 < changed.sum() < 16
    gray = torch.rand(4, 1, 8, 8).expand(-1, 3, -1, -1)
    g_out = color_jitter(gray, 1.0, torch.Generator().manual_seed(4))
    assert (g_out.max(1).values - g_out.min(1).values).max() < 1e-5  # gray stays gray (no chroma to rotate)
    batch = {"rgb": torch.rand(2, 3, 3, 8, 8), "depth": torch.rand(2, 3, 8, 8)}
    aug = augment_batch(batch, "color_jitter", 1.0, torch.Generator().manual_seed(0))
    assert aug["depth"] is batch["depth"] and aug["rgb"].shape == batch["rgb"].shape
    assert augment_batch(batch, "none", 1.0, g) is batch


def test_train_config_validation():
    for bad, match in [({"steps": 0}, "steps"), ({"lr": -1.0}, "lr"), ({"ema_decay": 1.0}, "ema_decay"),
                       ({"augment": "mixup"}, "augment"), ({"layer_decay": 0.0}, "layer_decay"),
                       ({"device": "tpu"}, "device"), ({"grad_accum": 0}, "grad_accum")]:
        with pytest.raises(ValueError, match=match):
            TrainConfig(**bad)
    assert PRESETS["mae-vit-b"].train.grad_accum == 8 and PRESETS["spa-tiny"].train == TrainConfig()
