"""spa-lite: SPA (3D spatial awareness for embodied representations) at lite and ViT-B scale.

Pipeline: ``data`` (generated multi-view RGB-D) → ``model`` (ViT encoder, feature volume,
heads) → ``render`` (rays, samplers, NeuS) → ``losses`` → ``train`` / ``pretrain``; then
``probe`` (camera pose), ``embodied`` (behaviour cloning on Meta-World), ``paper``
(the paper's tables and metrics) and ``plots``.
"""

__version__ = "0.1.0"


def load_encoder(path, map_location="cpu"):
    """Load a frozen encoder for downstream use (masking off, eval mode).

    ``path`` is any encoder spec (:mod:`spa_lite.model.registry`): a pre-training run folder or checkpoint
    file, ``"random:<preset>[:<seed>]"``, ``"zoo:<name>"`` (a shipped release, :mod:`spa_lite.zoo`),
    ``"timm:<model>[@<file>]"``, or an official checkpoint as ``spa:``, ``mae:``, ``vc1:``, ``dinov2:``,
    ``clip:``, ``r3m:`` or ``resnet50:<file>``.
    """
    from spa_lite.model.registry import load_encoder as _load

    return _load(path, map_location=map_location)


__all__ = ["load_encoder", "__version__"]
