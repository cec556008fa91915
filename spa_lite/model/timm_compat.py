"""timm, importable beside the CPU torch this kit pins.

timm (the ViTs and ResNets of every external encoder family, :mod:`spa_lite.model.registry`) imports
torchvision when it is imported: ``FrozenBatchNorm2d`` in its norm layers, the transforms and datasets of
``timm.data``, FX feature extraction. torchvision from PyPI does not import beside ``torch==2.13.0`` (the CPU
wheel: "operator torchvision::nms does not exist"), and no CPU build of it can be fetched here. So when
``import torchvision`` fails, :func:`import_timm` puts a stand-in for torchvision in ``sys.modules`` that
holds only the names timm imports at module level; each of them raises, naming itself, if timm ever
uses it. None is on the path of building a model, loading its weights and running its forward, which is
all the kit asks of timm (checked by ``tests/test_encoder_registry.py`` against timm's own modules).
Where a real torchvision imports (a CUDA install with its matching torchvision), it is used and nothing
is replaced. timm is installed without its dependencies (``environment-nodeps.txt``) for the same reason.
"""
from __future__ import annotations

import enum
import importlib
import importlib.machinery
import sys
import types

TIMM_VERSION = "1.0.31"  # environment-nodeps.txt pins it


class TorchvisionMissing(RuntimeError):
    pass


def _unavailable(name: str):
    def fail(*args, **kwargs):
        raise TorchvisionMissing(f"{name} needs torchvision, which does not import beside this torch; spa-lite's "
                                 f"use of timm (build, load, forward) does not need it")

    return fail


def _class(name: str) -> type:
    return type(name.rsplit(".", 1)[-1], (), {"__init__": lambda self, *a, **k: _unavailable(name)()})


# what timm 1.0 imports from torchvision at import time (timm.layers, timm.data, timm.utils)
_NAMES = {
    "torchvision.ops.misc": {"FrozenBatchNorm2d": "class"},
    "torchvision.transforms": {"ToTensor": "class"},
    "torchvision.transforms.functional": {"InterpolationMode": "enum"},
    "torchvision.models.feature_extraction": {"create_feature_extractor": "fn", "get_graph_node_names": "fn"},
    "torchvision.datasets": {n: "class" for n in ("CIFAR100", "CIFAR10", "MNIST", "KMNIST", "FashionMNIST",
                                                  "ImageFolder", "Places365", "INaturalist", "QMNIST", "ImageNet")},
}


class _StandIn(types.ModuleType):
    """A torchvision module of the stand-in: known names as above; any other attribute raises."""

    def __getattr__(self, attr: str):
        if attr.startswith("__"):
            raise AttributeError(attr)
        return _unavailable(f"{self.__name__}.{attr}")


def _install_stand_in() -> None:
    modules = {}
    for full in ["torchvision", "torchvision.ops", "torchvision.models", *_NAMES]:
        parts = full.split(".")
        for i in range(1, len(parts) + 1):
            name = ".".join(parts[:i])
            if name not in modules:
                m = _StandIn(name, "stand-in for torchvision (spa_lite.model.timm_compat)")
                m.__path__ = []  # a package, so submodules resolve
                # a spec, so importlib.util.find_spec answers (diffusers asks); no distribution metadata, so
                # libraries that check torchvision's version (diffusers) take it as absent
                m.__spec__ = importlib.machinery.ModuleSpec(name, None, origin="spa-lite stand-in", is_package=True)
                modules[name] = m
    for mod, names in _NAMES.items():
        for n, kind in names.items():
            full = f"{mod}.{n}"
            if kind == "enum":
                value = enum.Enum(n, {k: k.lower() for k in ("NEAREST", "NEAREST_EXACT", "BILINEAR", "BICUBIC",
                                                             "BOX", "HAMMING", "LANCZOS")})
            elif kind == "class":
                value = _class(full)
            else:
                value = _unavailable(full)
            setattr(modules[mod], n, value)
    for name, m in modules.items():  # parents hold their children as attributes, as real packages do
        parent, _, child = name.rpartition(".")
        if parent:
            setattr(modules[parent], child, m)
    sys.modules.update(modules)
    sys.modules["torchvision"].__version__ = "0.0+spa-lite-stand-in"


def torchvision_is_real() -> bool:
    m = sys.modules.get("torchvision")
    return m is not None and not isinstance(m, _StandIn)


def import_timm():
    """The ``timm`` module (the real one), with the torchvision stand-in where torchvision cannot import."""
    if "timm" in sys.modules:
        return sys.modules["timm"]
    if "torchvision" not in sys.modules:
        try:
            importlib.import_module("torchvision")
        except Exception:  # ImportError, or the RuntimeError of a torchvision built for another torch
            for k in [k for k in sys.modules if k == "torchvision" or k.startswith("torchvision.")]:
                del sys.modules[k]
            _install_stand_in()
    try:
        import timm
    except ImportError as e:
        raise ValueError(f"timm is not installed ({e}); `make setup` installs timm=={TIMM_VERSION} "
                         f"(environment-nodeps.txt), or `pip install --no-deps timm=={TIMM_VERSION}`") from e
    return timm


__all__ = ["import_timm", "torchvision_is_real", "TorchvisionMissing", "TIMM_VERSION"]
