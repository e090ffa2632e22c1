"""Frame ranges as the command line writes them: ``start:stop:step``, stop included."""

from __future__ import annotations

import math

from autorig.errors import AutorigError

#: A range of more frames is a typo (a step of 1e-12), not a request.
MAX_FRAMES = 1_000_000


def frame_range(start: float, stop: float, step: float, text: str, option: str = "--frames") -> list[float]:
    """Frames ``start, start + step, …`` up to ``stop`` (included, within 1e-9 of a step).

    ``text`` is the range as written, for the error: an AutorigError where a bound or the step is
    not finite, the step is not above 0, ``stop < start``, or the range holds over
    :data:`MAX_FRAMES` frames."""
    if not all(math.isfinite(x) for x in (start, stop, step)) or step <= 0 or stop < start:
        raise AutorigError(f"{option}: {text!r} is not a range start:stop:step with start <= stop and "
                           "a step above 0; write e.g. 0:30:5")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > MAX_FRAMES:
        raise AutorigError(f"{option}: {text!r} is {count:,} frames; at most {MAX_FRAMES:,} (use a larger step)")
    return [start + i * step for i in range(count)]
