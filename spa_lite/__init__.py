"""spa-lite: SPA (3D spatial awareness for embodied representations) at lite and ViT-B scale.

Pipeline: ``data`` (generated multi-view RGB-D) → ``model`` (ViT encoder, feature volume,
heads) → ``render`` (rays, samplers, NeuS) → ``losses`` → ``train`` / ``pretrain``; then
``probe`` (camera pose), ``embodied`` (behaviour cloning on Meta-World), ``paper``
(the paper's tables and metrics) and ``plots``.
"""

__version__ = "0.1.0"


def load_encoder(path, map_location="cpu"):
    """Load a frozen ViT encoder for downstream use (masking off, eval mode).

    ``path`` is a pre-training run folder, a checkpoint file, or ``"random:<preset>"``
    (e.g. ``"random:tiny"``) for a randomly initialised encoder with seed 0 — or
    ``"random:<preset>:<seed>"`` — or ``"zoo:<name>"`` for an encoder shipped in ``data/encoders``
    (:mod:`spa_lite.zoo`). See :func:`spa_lite.model.encoder.load_encoder`.
    """
    from spa_lite.model.encoder import load_encoder as _load

    return _load(path, map_location=map_location)


__all__ = ["load_encoder", "__version__"]
