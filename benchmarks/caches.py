"""The benchmarks' shared step: empty the library's process-wide caches before a timed first
evaluation, so that it pays what a fresh process (one bake) pays."""

from __future__ import annotations

import sys


def clear_process_caches() -> None:
    """Empty every cache of the library's modules that has a ``cache_clear`` (the ``functools``
    caches, and ``ik.cached_for_rest``, which keeps the IK solvers' rest references by rest
    data): the caches that outlive a graph (e.g. a ribbon's shape and voxel grid, kept by
    surface content)."""
    for name, module in list(sys.modules.items()):
        if name == "autorig" or name.startswith("autorig."):
            for obj in vars(module).values():
                if callable(getattr(obj, "cache_clear", None)):
                    obj.cache_clear()
