"""Animation clips: the ``clip.json`` format, loading with positions, checking against a rig, sampling.

A clip keys a rig's channels (``component.control.attribute``, as
``autorig channels`` lists them) over a frame range::

    {
      "autorig_clip": 1, "name": "walk", "rig": "../biped.yaml", "fps": 30,
      "frames": [0, 32], "loop": true,
      "channels": {
        "leg_L.foot.translate": {"interp": "spline", "keys": [[0, [0.09, 0.0, 0.25]], [16, [0.09, 0.12, -0.25]]]},
        "arm_L.switch.ik_fk_blend": {"interp": "step", "keys": [[0, 1.0], [20, 0.0]]}
      }
    }

Angles are in degrees; a key is ``[frame, value]``; a vector channel's value is
a list of 3 numbers and each component is its own curve, as Maya keys
translateX/Y/Z separately. The pydantic model :class:`Clip` is the single source
of truth for the format and its JSON Schema.

Every problem in a clip file is reported at once as ``FILE:LINE:COL: path: message``
(with a close-match suggestion for channel names), as a :class:`ClipError`.
"""

from __future__ import annotations

import itertools
import json
import math
from operator import itemgetter
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from autorig.errors import ClipError, Location, ProblemList, did_you_mean

FORMAT_VERSION = 1

Interp = Literal["step", "linear", "spline", "auto", "flat", "clamped"]
Number = Union[float, int]
Value = Union[float, Annotated[list[float], Field(min_length=1, max_length=4)]]


class ClipChannel(BaseModel):
    """Keys of one channel."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    interp: Interp = Field("auto", description="Tangents of every key, as animCurve evaluates them: step, linear, "
                                               "spline, auto (Maya's default), flat or clamped.")
    keys: list[tuple[float, Value]] = Field(min_length=1, description="Keys `[frame, value]` with frames strictly "
                                                                      "increasing; vector channels take `[x, y, z]`.")


class Clip(BaseModel):
    """An animation clip for one rig."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    autorig_clip: Literal[1] = Field(description="Format version of this file (currently 1).")
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.\- ]+$", description="Clip (glTF animation) name.")
    rig: str | None = Field(None, description="The rig spec this clip belongs to, relative to this file; lets "
                                              "`autorig bake --anim CLIP` run without naming the spec.")
    fps: float = Field(30.0, gt=0.0, le=1000.0, description="Frames per second.")
    frames: tuple[int, int] = Field(description="First and last frame, inclusive.")
    loop: bool = Field(False, description="The clip is a cycle: its last frame equals its first.")
    channels: dict[str, ClipChannel] = Field(default_factory=dict,
                                             description="Keys by channel name (`component.control.attribute`).")

    @property
    def frame_count(self) -> int:
        return self.frames[1] - self.frames[0] + 1

    def frame_numbers(self) -> np.ndarray:
        """(F,) float64 frame numbers of the clip."""
        return np.arange(self.frames[0], self.frames[1] + 1, dtype=np.float64)

    def times(self) -> np.ndarray:
        """(F,) seconds from the clip's first frame."""
        return (self.frame_numbers() - self.frames[0]) / self.fps


class LoadedClip:
    """A validated clip with where it came from (for error positions and the ``rig`` path)."""

    def __init__(self, clip: Clip, path: Path | None, positions):
        self.clip = clip
        self.path = path
        self.positions = positions

    @property
    def name(self) -> str:
        return self.clip.name

    def rig_path(self) -> Path | None:
        """The spec this clip names, resolved against the clip's folder."""
        if self.clip.rig is None:
            return None
        base = self.path.parent if self.path is not None else Path.cwd()
        return (base / self.clip.rig).resolve()

    def where(self, *path) -> Location:
        return self.positions.location(tuple(path))


def clip_json_schema() -> dict:
    """The JSON Schema of the clip format (for ``autorig schema --clip`` and editors)."""
    schema = Clip.model_json_schema(mode="validation")
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "autorig clip"
    return schema


# ----------------------------------------------------------------------------- loading


def load_clip(path: str | Path) -> LoadedClip:
    """Read and validate a clip file (format only; :func:`check_clip` checks it against a rig)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ClipError(f"clip file not found: {path}", location=Location(str(path))) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ClipError(f"cannot read clip file: {e}", location=Location(str(path))) from None
    return load_clip_text(text, str(path), path=path)


def load_clip_text(text: str, file: str = "<clip>", path: Path | None = None) -> LoadedClip:
    problems = ProblemList()
    non_finite: list[str] = []

    def constant(token: str):
        non_finite.append(token)
        return float("nan")

    try:
        data = json.loads(text, parse_constant=constant)
    except json.JSONDecodeError as e:
        raise ClipError(f"not valid JSON: {e.msg}", location=Location(file, e.lineno, e.colno)) from None
    positions = _LazyPositions(text, file)
    if not isinstance(data, dict):
        raise ClipError("a clip must be a JSON object with autorig_clip, name, frames and channels",
                        location=positions.location(()))
    for path_, value in _walk(data, ()):
        if isinstance(value, float) and not math.isfinite(value):
            problems.add(f"{_path_text(path_)}: non-finite number (NaN or Infinity) — write a real number",
                         positions.location(path_))
    data = _replace_non_finite(data)  # reported above; keep them from confusing the model's errors
    _check_key_order(data, positions, problems)
    clip = None
    try:
        clip = Clip.model_validate(data)
    except ValidationError as err:
        for e in err.errors():
            loc = tuple(e["loc"])
            message = e["msg"]
            hint = None
            if e["type"] == "extra_forbidden":
                valid = list(ClipChannel.model_fields) if "channels" in loc else list(Clip.model_fields)
                hint = did_you_mean(str(loc[-1]), valid)
                message = f"unknown key {loc[-1]!r}"
            problems.add(f"{_path_text(_data_path(data, loc))}: {message}",
                         positions.location(_data_path(data, loc), at_key=e["type"] == "extra_forbidden"), hint)
    if clip is not None and clip.frames[1] < clip.frames[0]:
        problems.add(f"frames: the last frame {clip.frames[1]} comes before the first {clip.frames[0]}",
                     positions.location(("frames",)))
    problems.raise_if_any(ClipError)
    return LoadedClip(clip, path, positions)


def check_clip(loaded: LoadedClip, channels: dict) -> None:
    """Check a clip against a rig's channels: names exist, values have the channel's size."""
    problems = ProblemList()
    for name, channel in loaded.clip.channels.items():
        target = channels.get(name)
        if target is None:
            problems.add(f"channels.{name}: the rig has no channel {name!r}",
                         loaded.positions.location(("channels", name), at_key=True),
                         did_you_mean(name, channels) or "run `autorig channels SPEC` to list them")
            continue
        size = int(np.prod(target.shape)) if target.shape else 1
        if _values_of_size(channel.keys, size):
            continue
        for i, (_frame, value) in enumerate(channel.keys):
            got = len(value) if isinstance(value, list) else 1
            if got != size or (size == 1 and isinstance(value, list)):
                want = "a number" if size == 1 else f"a list of {size} numbers"
                problems.add(f"channels.{name}.keys[{i}]: value must be {want} for this {target.type} channel",
                             loaded.positions.location(("channels", name, "keys", i, 1)))
    problems.raise_if_any(ClipError)


def _values_of_size(keys, size: int) -> bool:
    """True when every key's value is ``size`` numbers (a number for 1, else a list): the whole
    channel at once (a long clip has tens of thousands of keys); False leaves the key-by-key check
    to say which keys are wrong."""
    values = list(map(itemgetter(1), keys))
    types = set(map(type, values))
    if size == 1:
        return list not in types
    return types == {list} and set(map(len, values)) == {size}


# ----------------------------------------------------------------------------- sampling


class ClipSampler:
    """A clip's channels as animCurves, built once, evaluated at any frames.

    ``sampler(frames)`` → graph plug -> ``(F,)`` or ``(F, 3)`` float64 in user units (degrees for
    angles), ready for ``Graph.evaluate(inputs=...)``. Each component is its own animCurve, as Maya
    keys translateX/Y/Z separately (a vector channel's components share their key times, so they
    are evaluated together); values are clamped to the channel's limits.
    """

    def __init__(self, clip: Clip, channels: dict):
        from autorig.math.keys import AnimCurve

        self.curves: list[tuple[object, AnimCurve]] = []
        for name, keyed in clip.channels.items():
            target = channels[name]
            times, values = _key_arrays(keyed.keys)
            self.curves.append((target, AnimCurve.from_keys(times, values if target.shape else values[:, 0],
                                                            keyed.interp)))

    def restricted(self, keep) -> "ClipSampler":
        """The same curves for only the graph plugs for which ``keep(plug)`` is true (no rebuild)."""
        sampler = object.__new__(type(self))
        sampler.curves = [entry for entry in self.curves if keep(entry[0].plug)]
        return sampler

    def __call__(self, frames) -> dict[str, np.ndarray]:
        query = np.asarray(frames, dtype=np.float64)
        out: dict[str, np.ndarray] = {}
        for target, curve in self.curves:
            sampled = curve(query)
            if target.min is not None or target.max is not None:
                sampled = np.clip(sampled, target.min, target.max)
            out[target.plug] = sampled
        return out


def _key_arrays(keys) -> tuple[np.ndarray, np.ndarray]:
    """Key frames ``(K,)`` and values ``(K, C)`` float64 of a channel's keys ``[(frame, value), ...]``
    (value a number, or a list of C numbers in every key). Flat iterators over ``map``: on a long
    clip ``np.array`` of a list of small lists costs more than building the curves."""
    count = len(keys)
    times = np.fromiter(map(itemgetter(0), keys), dtype=np.float64, count=count)
    values = list(map(itemgetter(1), keys))
    if not isinstance(values[0], list):
        try:
            return times, np.fromiter(values, dtype=np.float64, count=count)[:, None]
        except (TypeError, ValueError):  # a list among the numbers
            raise _mixed_sizes() from None
    try:
        widths = set(map(len, values))
    except TypeError:  # a number among the lists
        raise _mixed_sizes() from None
    if len(widths) != 1:
        raise _mixed_sizes()
    width = len(values[0])
    flat = np.fromiter(itertools.chain.from_iterable(values), dtype=np.float64, count=count * width)
    return times, flat.reshape(count, width)


def _mixed_sizes() -> ClipError:
    return ClipError("a channel's keys must all have the same size of value (run check_clip for where)")


def sample_clip(clip: Clip, channels: dict, frames: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Evaluate every keyed channel at ``frames`` (default: every frame of the clip); see
    :class:`ClipSampler`."""
    return ClipSampler(clip, channels)(clip.frame_numbers() if frames is None else frames)


def template(name: str, channels: dict, *, rig: str | None = None, fps: float = 30.0,
             frames: tuple[int, int] = (0, 30)) -> dict:
    """A clip document with every channel keyed once at its default (``autorig clip new``)."""
    doc = {"autorig_clip": FORMAT_VERSION, "name": name, "fps": fps, "frames": list(frames), "loop": False,
           "channels": {}}
    if rig is not None:
        doc["rig"] = rig
    for cname, channel in sorted(channels.items()):
        default = channel.default
        value = [float(x) for x in np.asarray(default).reshape(-1)] if channel.shape else float(default)
        doc["channels"][cname] = {"interp": "auto", "keys": [[frames[0], value]]}
    return doc


# ----------------------------------------------------------------------------- helpers


def _replace_non_finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return 0.0
    if isinstance(value, dict):
        return {k: _replace_non_finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_replace_non_finite(v) for v in value]
    return value


def _check_key_order(data: dict, positions, problems: ProblemList) -> None:
    """Key frames must increase strictly in every channel (checked on the raw data, so it is
    reported together with every other problem)."""
    channels = data.get("channels")
    if not isinstance(channels, dict):
        return
    for name, channel in channels.items():
        keys = channel.get("keys") if isinstance(channel, dict) else None
        if not isinstance(keys, list):
            continue
        frames = [k[0] if isinstance(k, list) and k and isinstance(k[0], (int, float)) else None for k in keys]
        for i in range(1, len(frames)):
            a, b = frames[i - 1], frames[i]
            if a is not None and b is not None and b <= a:
                problems.add(f"channels.{name}.keys[{i}]: keys out of order: frame {b:g} after frame {a:g} "
                             "(frames must increase strictly)", positions.location(("channels", name, "keys", i)))


def _walk(value, path):
    yield path, value
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _walk(v, path + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _walk(v, path + (i,))


def _path_text(path) -> str:
    text = ""
    for part in path:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += ("." if text else "") + str(part)
    return text or "(document)"


def _data_path(data, loc: tuple) -> tuple:
    """Pydantic's error location without the union-member steps it inserts."""
    path, node = [], data
    for part in loc:
        if isinstance(node, dict) and part in node:
            path.append(part)
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and part < len(node):
            path.append(part)
            node = node[part]
    return tuple(path)


class _LazyPositions:
    """Line/column of values in a JSON document, worked out only when a problem needs one.

    JSON is YAML flow syntax, so the spec's position-keeping YAML loader finds the marks; composing a
    long clip that way is slow and memory-hungry, so a clip without problems never pays for it.
    """

    def __init__(self, text: str, file: str):
        self.text, self.file = text, file
        self._positions = None

    def location(self, path, *, at_key: bool = False) -> Location:
        if self._positions is None:
            from autorig.spec.yaml_positions import Positions, load_yaml_with_positions

            try:
                _data, self._positions = load_yaml_with_positions(self.text, self.file)
            except Exception:  # a JSON oddity YAML rejects: fall back to file-level positions
                self._positions = Positions(self.file)
        return self._positions.location(path, at_key=at_key)

