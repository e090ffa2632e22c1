"""autorig.math: pure-numpy rigging math. Every convention of the project is stated here, once.

Conventions (other modules refer here instead of restating them):

- **Column vectors.** A point transforms as ``p' = M @ p``. Maya's docs use row vectors:
  a Maya product ``A*B*C`` is our ``C.T @ B.T @ A.T``.
- **World matrices** compose as ``W = W_parent @ M_local``.
- **Matrix layout.** 4×4 transforms are ``(..., 4, 4) float64`` with the translation in
  ``M[..., :3, 3]`` and bottom row (0, 0, 0, 1). The 3×3 part factors as
  ``rotation @ shear @ scale`` with Maya's shear ``[[1, xy, xz], [0, 1, yz], [0, 0, 1]]``.
- **Quaternions** are ``(..., 4)`` in order (x, y, z, w) (glTF's order), Hamilton product;
  ``quat_multiply(a, b)`` applies ``b`` first, like ``R(a) @ R(b)``.
- **Angles** are radians inside all math and node computations; degrees only at user-facing
  edges (set_attr/get_attr on angle attributes, specs, clips, expressions).
- **Rotation orders** have Maya's meaning: "xyz" applies X first, so the column matrix is
  ``R = Rz @ Ry @ Rx``. Names and Maya's rotateOrder enum: 0 xyz, 1 yzx, 2 zxy, 3 xzy,
  4 yxz, 5 zyx. Euler triples are stored in attribute order (rotateX, rotateY, rotateZ)
  whatever the rotation order.
- **Batching.** Every function works over arbitrary leading axes, which broadcast. Animated
  values have frames as the leading axis (``(F,)``, ``(F, 3)``, ``(F, 4, 4)``); constants have
  none, and no function adds a frame axis that its inputs do not have.
- **Degenerate input** (zero vectors, zero scale, parallel aim/up, gimbal lock, undefined twist)
  never yields NaN; each function documents what it returns instead.
"""

from .vectors import *  # noqa: F401,F403
from .matrices import *  # noqa: F401,F403
from .quaternions import *  # noqa: F401,F403
from .euler import *  # noqa: F401,F403
from .quantize import *  # noqa: F401,F403
from .triangles import *  # noqa: F401,F403
from . import vectors, matrices, quaternions, euler, quantize, components, triangles  # noqa: F401

# ---- Re-exports added by the owners of nurbs.py and keys.py (one line each) ----
from .nurbs import *  # noqa: F401,F403
from .keys import *  # noqa: F401,F403
