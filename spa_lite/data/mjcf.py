"""A small MJCF writer for procedural scenes: textures, materials, labelled geoms, lights.

Every geom gets a unique name and a class id from :mod:`spa_lite.data.classes`; after
compiling, :meth:`SceneBuilder.geom_class_table` turns the names into a per-geom-id
lookup used to convert MuJoCo's segmentation (geom ids) into semantic class ids.
The scene has one camera, ``"view"``, whose pose the renderer sets per frame
(``ipd = 0`` so the mono image is rendered from exactly that pose).
Textures are MuJoCo builtins (checker / gradient / flat with random marks), so no
image files are needed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from spa_lite.data.classes import CLASS_IDS

TEXTURE_BUILTINS = ("checker", "gradient", "flat")
MARKS = ("none", "edge", "cross", "random")


def _fmt(values) -> str:
    return " ".join(f"{float(v):.5g}" for v in np.atleast_1d(values))


@dataclass
class SceneBuilder:
    """Collects assets and geoms; ``xml()`` writes the MJCF."""

    fovy: float = 60.0  # vertical field of view of the "view" camera, degrees
    extent: float = 5.0  # scene size hint; MuJoCo scales near/far planes by it
    znear: float = 0.01  # near plane, as a fraction of extent
    zfar: float = 10.0  # far plane, as a fraction of extent
    headlight: float = 0.35  # ambient+diffuse of the headlight (0 = off)
    _assets: list[str] = field(default_factory=list)
    _body: list[str] = field(default_factory=list)
    _names: list[tuple[str, int]] = field(default_factory=list)
    _n_mat: int = 0

    def material(self, rng: np.random.Generator, rgb=None, builtin: str | None = None,
                 repeat: float = 1.0, mark_prob: float = 0.4, plain: bool = False) -> str:
        """A random textured material (or a flat colour when ``plain``); returns its name."""
        name = f"mat{self._n_mat}"
        self._n_mat += 1
        rgb1 = np.asarray(rgb if rgb is not None else rng.uniform(0.05, 0.95, 3))
        if plain:
            self._assets.append(f'<material name="{name}" rgba="{_fmt(rgb1)} 1" specular="0.1"/>')
            return name
        builtin = builtin or TEXTURE_BUILTINS[int(rng.integers(len(TEXTURE_BUILTINS)))]
        rgb2 = np.clip(rgb1 * rng.uniform(0.3, 1.6, 3) + rng.uniform(-0.15, 0.15, 3), 0, 1)
        mark = MARKS[int(rng.integers(1, len(MARKS)))] if rng.random() < mark_prob else "none"
        markrgb = rng.uniform(0, 1, 3)
        extra = f' random="{rng.uniform(0.01, 0.08):.3f}"' if mark == "random" else ""
        self._assets.append(
            f'<texture name="tex{name}" type="2d" builtin="{builtin}" rgb1="{_fmt(rgb1)}" '
            f'rgb2="{_fmt(rgb2)}" mark="{mark}" markrgb="{_fmt(markrgb)}"{extra} '
            f'width="64" height="64"/>')
        self._assets.append(f'<material name="{name}" texture="tex{name}" '
                            f'texrepeat="{_fmt([repeat, repeat])}" texuniform="true" specular="0.1"/>')
        return name

    def geom(self, cls: str, type: str, size, pos, material: str, euler=(0.0, 0.0, 0.0)) -> str:
        """Add a labelled static geom to the world body; returns its name."""
        name = f"g{len(self._names)}_{cls}"
        self._names.append((name, CLASS_IDS[cls]))
        self._body.append(f'<geom name="{name}" type="{type}" size="{_fmt(size)}" pos="{_fmt(pos)}" '
                          f'euler="{_fmt(euler)}" material="{material}"/>')
        return name

    def light(self, pos, diffuse: float = 0.5, directional: bool = False, dir=(0, 0, -1)) -> None:
        d = np.clip(diffuse, 0, 1)
        self._body.append(f'<light pos="{_fmt(pos)}" dir="{_fmt(dir)}" diffuse="{d:.3f} {d:.3f} {d:.3f}" '
                          f'directional="{str(directional).lower()}" castshadow="false"/>')

    def xml(self) -> str:
        h = float(np.clip(self.headlight, 0, 1))
        return "\n".join([
            '<mujoco model="spa_lite_scene">',
            '<compiler angle="radian"/>',
            f'<statistic extent="{self.extent:.4g}" center="0 0 1"/>',
            f'<visual><map znear="{self.znear:.4g}" zfar="{self.zfar:.4g}"/>'
            f'<quality offsamples="0" shadowsize="0"/>'
            f'<headlight ambient="{h * 0.6:.3f} {h * 0.6:.3f} {h * 0.6:.3f}" diffuse="{h:.3f} {h:.3f} {h:.3f}"/>'
            '</visual>',
            '<asset>', *self._assets, '</asset>',
            '<worldbody>',
            f'<camera name="view" pos="0 0 1" fovy="{self.fovy:.6g}" ipd="0"/>',
            *self._body,
            '</worldbody>',
            '</mujoco>',
        ])

    def geom_class_table(self, model) -> np.ndarray:
        """Class id per geom id [ngeom] (int64) for a model compiled from :meth:`xml`."""
        table = np.zeros(model.ngeom, dtype=np.int64)
        for name, cls in self._names:
            table[model.geom(name).id] = cls
        return table

    def compile(self):
        """(model, data, geom class table) of this scene, forward-computed."""
        import mujoco

        model = mujoco.MjModel.from_xml_string(self.xml())
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        return model, data, self.geom_class_table(model)
