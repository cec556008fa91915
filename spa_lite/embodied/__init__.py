"""Embodied evaluation on Meta-World: behaviour cloning from pixels with a frozen encoder.

The VC-1 protocol (SPA paper Appendix B; /work/shared/notes/vc1_protocol.md) at lite
scale: scripted-expert demos rendered from a fixed camera (:mod:`demos`, :mod:`envs`),
frozen [CLS] features with a flare-fused 3-frame history + proprio (:mod:`policy`,
:mod:`bc`), seeded parallel rollouts (:mod:`rollout`), long-format results
(:mod:`results`), one call for an encoder (:mod:`runner`), CLI ``python -m spa_lite.embodied``.
"""
from spa_lite.embodied.runner import EmbodiedConfig, parse_seeds, run_embodied
from spa_lite.embodied.tasks import VC1_METAWORLD_TASKS, parse_tasks, resolve_task

__all__ = ["EmbodiedConfig", "run_embodied", "parse_seeds", "VC1_METAWORLD_TASKS", "parse_tasks", "resolve_task"]
