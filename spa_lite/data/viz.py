"""Pictures of generated data: views side by side, and a fused point cloud of one sample."""
from __future__ import annotations

import numpy as np

from spa_lite.data.checks import fuse_views
from spa_lite.data.classes import CLASS_NAMES


def _cmap_classes():
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    base = plt.get_cmap("tab20")(np.linspace(0, 1, 20))
    colours = np.concatenate([[[0, 0, 0, 1]], base, base])[: len(CLASS_NAMES)]  # void black
    return ListedColormap(colours)


def views_figure(samples: dict, views: int = 3):
    """Rows: family × (RGB, depth, semantics); columns: the first ``views`` views of one sample."""
    import matplotlib.pyplot as plt

    fams = list(samples)
    fig, axes = plt.subplots(len(fams), 3 * views, figsize=(2.0 * 3 * views, 2.2 * len(fams)), squeeze=False)
    cm = _cmap_classes()
    for r, fam in enumerate(fams):
        s = samples[fam]
        v_max = float(s["depth"].max())
        for v in range(min(views, s["rgb"].shape[0])):
            ax_rgb, ax_d, ax_s = axes[r, 3 * v: 3 * v + 3]
            ax_rgb.imshow(s["rgb"][v].permute(1, 2, 0).numpy())
            im = ax_d.imshow(s["depth"][v].numpy(), cmap="viridis", vmin=0, vmax=v_max)
            ax_s.imshow(s["semantic"][v].numpy(), cmap=cm, vmin=0, vmax=len(CLASS_NAMES) - 1,
                        interpolation="nearest")
            ax_rgb.set_title(f"{fam} view {int(s['view_ids'][v])}: RGB", fontsize=8)
            ax_d.set_title("depth (m)", fontsize=8)
            ax_s.set_title("semantic class", fontsize=8)
        fig.colorbar(im, ax=axes[r, 3 * views - 2], fraction=0.046, pad=0.02, label="m")
    for ax in axes.flat:
        ax.set_xticks([]), ax.set_yticks([])
    fig.tight_layout()
    return fig


def point_cloud_figure(sample: dict, stride: int = 1, max_points: int = 30000, seed: int = 0):
    """The sample's views fused in the world frame: RGB-coloured 3D scatter, top view coloured by view."""
    import matplotlib.pyplot as plt

    xyz, rgb, vid = fuse_views(sample, stride)
    if len(xyz) > max_points:
        keep = np.random.default_rng(seed).choice(len(xyz), max_points, replace=False)
        xyz, rgb, vid = xyz[keep], rgb[keep], vid[keep]
    T = sample["cam2world"].numpy()
    fig = plt.figure(figsize=(12, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.scatter(xyz[:, 0], xyz[:, 1], xyz[:, 2], c=np.clip(rgb, 0, 1), s=1.0, depthshade=False)
    ax.scatter(T[:, 0, 3], T[:, 1, 3], T[:, 2, 3], c="red", s=30, marker="^", label="cameras")
    for t in T:  # optical axes, 0.3 × scene size
        L = 0.15 * float(np.ptp(xyz, axis=0).max())
        ax.plot(*[[t[k, 3], t[k, 3] + L * t[k, 2]] for k in range(3)], c="red", lw=1)
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")
    ax.set_title(f"{sample['scene_id']}: {T.shape[0]} views fused (RGB)")
    ax.legend(loc="upper left")
    ax2 = fig.add_subplot(1, 2, 2)
    sc = ax2.scatter(xyz[:, 0], xyz[:, 1], c=vid, cmap="tab10", s=1.0, vmin=0, vmax=9)
    ax2.scatter(T[:, 0, 3], T[:, 1, 3], c="red", s=30, marker="^", label="cameras")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x (m)"), ax2.set_ylabel("y (m)")
    ax2.set_title("top view, coloured by source view")
    handles = [plt.Line2D([], [], ls="", marker="o", color=sc.cmap(sc.norm(v)), label=f"view {v}")
               for v in range(T.shape[0])]
    ax2.legend(handles=handles + [ax2.collections[1]], fontsize=7, loc="best")
    fig.tight_layout()
    return fig
