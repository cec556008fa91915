"""Zero-shot camera-pose probe (paper Sec. 5 Finding 6, Appendix F) and feature-map pictures (Fig. 5).

- :mod:`~spa_lite.probe.geometry` — relative-pose targets, quaternions, pose errors.
- :mod:`~spa_lite.probe.features` — frozen [CLS] / mean-patch features with a cache.
- :mod:`~spa_lite.probe.model`, :mod:`~spa_lite.probe.train` — BN + MLP 512/256/128 probe, MSE,
  AdamW + OneCycle.
- :mod:`~spa_lite.probe.run` — end to end, per-seed resumable (``python -m spa_lite.probe``).
- :mod:`~spa_lite.probe.feature_maps` — joint-PCA feature pictures and a multi-view
  consistency score.
"""
from spa_lite.probe.geometry import (geodesic_error, matrix_to_quaternion, pose_from_target, pose_target,
                                     quaternion_to_matrix, relative_pose, translation_error)
from spa_lite.probe.model import PoseProbe
from spa_lite.probe.run import format_table, run_probe, run_probes, summary_frame
from spa_lite.probe.train import ProbeConfig, make_pairs, train_probe

__all__ = ["geodesic_error", "matrix_to_quaternion", "pose_from_target", "pose_target", "quaternion_to_matrix",
           "relative_pose", "translation_error", "PoseProbe", "ProbeConfig", "make_pairs", "train_probe",
           "run_probe", "run_probes", "summary_frame", "format_table"]
