"""The ViT encoder: MAE masking, mask-token refill, DPT read-out, presets, load_encoder."""
import dataclasses

import pytest
import torch

import spa_lite
from spa_lite.model.encoder import (ENCODER_PRESETS, EncoderConfig, ViTEncoder, build_encoder,
                                    encoder_config, random_masking)
from spa_lite.model.pos_embed import sincos_2d
from spa_lite.utils.io import atomic_torch_save


def test_random_masking_ratio_is_exact_and_per_sample():
    ids_keep, mask = random_masking(5, 64, 0.75, generator=torch.Generator().manual_seed(0))
    assert ids_keep.shape == (5, 16)
    assert torch.all(mask.sum(1) == 48)
    # kept ids are exactly the zeros of the mask
    for b in range(5):
        assert set(ids_keep[b].tolist()) == set(torch.nonzero(mask[b] == 0).flatten().tolist())
    # different samples get different masks
    assert not torch.equal(mask[0], mask[1])


def test_masked_positions_hold_the_mask_token_and_visible_ones_do_not():
    enc = build_encoder("tiny", seed=0)
    x = torch.rand(2, 3, 64, 64)
    out = enc.forward_encoder(x, mask_ratio=0.5, generator=torch.Generator().manual_seed(1))
    tok, mask = out["patch_tokens"], out["mask"].bool()
    assert tok.shape == (2, 64, 192)
    mt = enc.mask_token[0, 0]
    assert torch.allclose(tok[mask], mt.expand(int(mask.sum()), -1))
    assert not torch.isclose(tok[~mask], mt.expand(int((~mask).sum()), -1)).all(dim=1).any()


def test_masking_changes_visible_tokens_only_through_attention_context():
    """With mask_ratio 0 the encoder sees everything; features differ from the masked run."""
    enc = build_encoder("tiny", seed=0).eval()
    x = torch.rand(1, 3, 64, 64)
    a = enc.forward_features(x)["cls"]
    b = enc.forward_encoder(x, mask_ratio=0.5)["cls"]
    assert not torch.allclose(a, b)
    assert torch.allclose(a, enc.forward_features(x)["cls"])  # deterministic in eval


def test_readout_map_concatenates_cls_to_every_patch_token_row_major():
    enc = build_encoder("tiny", seed=0).eval()
    x = torch.rand(2, 3, 64, 64)
    grid, mask = enc.readout_map(x)
    f = enc.forward_features(x)
    assert grid.shape == (2, 384, 8, 8) and mask.sum() == 0
    # patch (row 2, col 5) is token 2*8+5
    assert torch.allclose(grid[:, :192, 2, 5], f["patch_tokens"][:, 21])
    assert torch.allclose(grid[:, 192:, 2, 5], f["cls"])
    assert torch.allclose(grid[:, 192:, 7, 0], f["cls"])


def test_other_input_sizes_and_bad_sizes():
    enc = build_encoder("tiny", seed=0)
    assert enc.forward_features(torch.rand(1, 3, 112, 112))["patch_tokens"].shape == (1, 196, 192)
    with pytest.raises(ValueError, match="patch_size"):
        enc.forward_features(torch.rand(1, 3, 60, 64))
    with pytest.raises(ValueError, match=r"images must be"):
        enc.forward_features(torch.rand(1, 1, 64, 64))


def test_sincos_embeddings_are_distinct_and_bounded():
    pe = sincos_2d(192, 8, 8)
    assert pe.shape == (64, 192) and pe.abs().max() <= 1.0
    d = torch.cdist(pe, pe)
    assert (d + torch.eye(64) * 10).min() > 0.1  # every position distinct
    with pytest.raises(ValueError, match="divisible by 4"):
        sincos_2d(190, 8, 8)


def test_presets_and_config_validation():
    assert encoder_config("vit-b").embed_dim == 768 and encoder_config("vit-b").depth == 12
    assert encoder_config("vit-b").num_heads == 12 and encoder_config("vit-b").patch_size == 16
    assert encoder_config("tiny", depth=3).depth == 3
    with pytest.raises(ValueError, match="preset='vit-x' does not exist"):
        encoder_config("vit-x")
    with pytest.raises(ValueError, match="unknown encoder config key 'mask_ratio'"):
        encoder_config("tiny", mask_ratio=0.5)  # the method's, not the encoder's (spa_lite.configs)
    with pytest.raises(ValueError, match="unknown encoder config key"):
        encoder_config("tiny", embed=3)
    with pytest.raises(ValueError, match="multiple of patch_size"):
        EncoderConfig(img_size=60, patch_size=8)
    assert set(ENCODER_PRESETS) >= {"tiny", "small", "vit-b"}


def test_vit_b_forward_shapes_on_meta_device():
    with torch.device("meta"):
        enc = ViTEncoder(encoder_config("vit-b"))
        out = enc.forward_features(torch.empty(1, 3, 224, 224))
    assert out["cls"].shape == (1, 768) and out["patch_tokens"].shape == (1, 196, 768)
    assert sum(p.numel() for p in enc.parameters()) == 85_647_360 + 768  # timm ViT-B/16 without head and learnable pos-embed, + mask token


def test_load_encoder_random_spec_is_seeded_and_frozen():
    a, b, c = (spa_lite.load_encoder(s) for s in ("random:tiny", "random:tiny:0", "random:tiny:1"))
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    assert not torch.equal(a.patch_embed.weight, c.patch_embed.weight)
    assert not a.training and not any(p.requires_grad for p in a.parameters())


def test_load_encoder_from_checkpoint_prefers_ema(tmp_path):
    enc = build_encoder("tiny", seed=3)
    ema = {k: v + 1.0 for k, v in enc.state_dict().items()}
    run = tmp_path / "run"
    atomic_torch_save({"encoder_config": dataclasses.asdict(enc.config), "encoder": enc.state_dict(),
                       "encoder_ema": ema}, run / "checkpoint.pt")
    loaded = spa_lite.load_encoder(run)
    assert torch.equal(loaded.patch_embed.weight, ema["patch_embed.weight"])


def test_load_encoder_rejects_bad_paths(tmp_path):
    with pytest.raises(ValueError, match="neither a run folder"):
        spa_lite.load_encoder(tmp_path / "missing")
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    with pytest.raises(ValueError, match="cannot be read as a torch file"):
        spa_lite.load_encoder(junk)
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an spa-lite checkpoint"):
        spa_lite.load_encoder(tmp_path / "other.pt")
    # the right keys, but no state dict of tensors in them: named, not a load_state_dict traceback
    cfg = dataclasses.asdict(build_encoder("tiny").config)
    for state, why in (({}, "empty"), ([1, 2], "list"), ({"a": 1}, "not all tensors")):
        torch.save({"encoder_config": cfg, "encoder_ema": state}, tmp_path / "empty.pt")
        with pytest.raises(ValueError, match=rf"not an spa-lite checkpoint: 'encoder_ema' is not a state dict of "
                                             rf"tensors \({why}\)"):
            spa_lite.load_encoder(tmp_path / "empty.pt")
    torch.save({"encoder_config": cfg, "encoder": {"w": torch.zeros(2)}}, tmp_path / "wrong.pt")
    with pytest.raises(ValueError, match="'encoder' does not fit its 'encoder_config'"):
        spa_lite.load_encoder(tmp_path / "wrong.pt")
    torch.save({"encoder_config": 3, "encoder": {"w": torch.zeros(2)}}, tmp_path / "cfg.pt")
    with pytest.raises(ValueError, match="'encoder_config' is a int"):
        spa_lite.load_encoder(tmp_path / "cfg.pt")
    for bad in ("random:tiny:abc", "random:huge", "random:tiny:1:2", "random:tiny:-1"):
        with pytest.raises(ValueError, match=r"not 'random:<preset>\[:<seed>\]'"):
            spa_lite.load_encoder(bad)
