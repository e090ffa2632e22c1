"""The benchmarks' shared step: empty the library's process-wide caches before a timed first
evaluation, so that it pays what a fresh process (one bake) pays."""

from __future__ import annotations

import sys


def clear_process_caches() -> None:
    """Empty every ``functools`` cache of the library's modules: the caches that outlive a graph
    (a ribbon's shape and voxel grid kept by surface content, spline IK's tables by chain size)."""
    for name, module in list(sys.modules.items()):
        if name == "autorig" or name.startswith("autorig."):
            for obj in vars(module).values():
                if callable(getattr(obj, "cache_clear", None)):
                    obj.cache_clear()
