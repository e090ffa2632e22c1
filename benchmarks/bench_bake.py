"""Bake-and-write benchmarks (issue: shadow skeleton, clips, bake and glTF).

The bundled biped (falling back to the test tentacle if the biped spec is absent) baked and
written over 1,000, 10,000 and 100,000 frames of a clip that keys every rotate channel every
10 frames: frames per second, peak memory, file size with and without key reduction.
Reference (issue 6): Blender 4.5 needs ~1 s to bake and ~2 s to export 1,000 frames of a
21-bone IK character with 20k vertices, and ~1 GB for 16,000 frames. Targets: 10,000 frames
baked and written in under 0.5 s, memory flat in clip length and under 300 MB, animation data
at least 5x smaller than writing every frame.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FRAME_COUNTS = tuple(int(n) for n in os.environ.get("AUTORIG_BENCH_FRAMES", "1000,10000,100000").split(","))
SPECS = [ROOT / "specs" / "biped.yaml", ROOT / "tests" / "pipeline" / "data" / "fk_tentacle.yaml"]


WALK = ROOT / "specs" / "clips" / "biped_walk.json"


def long_clip(channels: dict, frames: int, spec: Path) -> dict:
    """A clip of ``frames`` frames: the bundled walk cycle repeated (translations carried on from cycle
    to cycle, like Maya's cycleRelative infinity) for the biped; for another rig, every rotate channel
    keyed every 10 frames with smooth pseudo-random angles."""
    if spec.stem == "biped" and WALK.exists():
        walk = json.loads(WALK.read_text())
        first, last = walk["frames"]
        period = last - first
        keyed = {}
        for name, channel in walk["channels"].items():
            keys = [k for k in channel["keys"] if k[0] < last]
            drift = 0.0
            if isinstance(keys[0][1], list):
                end = next((k[1] for k in channel["keys"] if k[0] == last), keys[0][1])
                drift = np.subtract(end, keys[0][1]) if name.endswith("translate") else 0.0
            out = []
            for cycle in range(frames // period + 1):
                for frame, value in keys:
                    f = frame - first + cycle * period
                    if f < frames:
                        v = (np.asarray(value) + cycle * np.asarray(drift)).tolist() if isinstance(value, list) \
                            else value
                        out.append([f, v])
            keyed[name] = {"interp": channel.get("interp", "auto"), "keys": out}
        return {"autorig_clip": 1, "name": f"walk_{frames}", "rig": str(spec), "fps": walk["fps"],
                "frames": [0, frames - 1], "channels": keyed}
    rng = np.random.default_rng(0)
    keyed = {}
    for name, channel in sorted(channels.items()):
        if not name.endswith(".rotate"):
            continue
        times = np.arange(0, frames + 1, 10)
        phase, amp = rng.uniform(0, 2 * np.pi, 3), rng.uniform(5, 25, 3)
        values = amp * np.sin(times[:, None] / 37.0 + phase)
        keyed[name] = {"interp": "spline", "keys": [[int(t), [float(v) for v in row]] for t, row in zip(times, values)]}
    return {"autorig_clip": 1, "name": f"bench_{frames}", "rig": str(spec), "fps": 30, "frames": [0, frames - 1],
            "channels": keyed}


def run() -> list[dict]:
    import autorig.cli  # noqa: F401  (the CLI's process settings: one BLAS thread, malloc keeps freed blocks)
    from autorig.anim.clip import load_clip
    from autorig.gltf.write import glb_bytes
    from autorig.pipeline.character import bake_clips, build_character, character_asset

    spec = next(p for p in SPECS if p.exists())
    try:
        character = build_character(spec)
    except Exception:  # the biped may be mid-construction: measure on the test rig
        spec = SPECS[-1]
        character = build_character(spec)
    rows = [{"benchmark": f"bake: rig {spec.stem}", "value": len(character.rig.deform_joints), "unit": "joints",
             "target": ""}]
    with tempfile.TemporaryDirectory() as tmp:
        for frames in FRAME_COUNTS:
            path = Path(tmp) / f"clip_{frames}.json"
            path.write_text(json.dumps(long_clip(character.rig.channels, frames, spec)))
            loaded = load_clip(path)
            # Timed without tracemalloc (it slows every numpy allocation), CPU time of the best
            # of five runs (wall time on a shared machine is noise, and CPU time still varies with the
            # other tenants' cache pressure); memory from a further, traced run.
            seconds = float("inf")
            for _ in range(5 if frames <= 10_000 else 1):
                t0 = time.process_time()
                baked = bake_clips(character, [loaded], 0.1)
                data = glb_bytes(character_asset(character, baked))
                seconds = min(seconds, time.process_time() - t0)
            tracemalloc.start()
            glb_bytes(character_asset(character, bake_clips(character, [loaded], 0.1)))
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            base = len(glb_bytes(character_asset(character, [])))  # the same file without animation
            every_frame = frames * character.shadow.count * (3 + 4 + 3) * 4 + frames * 4  # float32 TRS + times
            rows.append({"benchmark": f"bake+write {frames:,} frames (CPU)", "value": seconds, "unit": "s",
                         "target": "< 0.5 s" if frames == 10_000 else ""})
            rows.append({"benchmark": f"bake+write {frames:,} frames: speed", "value": frames / seconds,
                         "unit": "frames/s", "target": ""})
            rows.append({"benchmark": f"bake+write {frames:,} frames: peak memory", "value": peak / 1e6, "unit": "MB",
                         "target": "< 300 MB, flat"})
            rows.append({"benchmark": f"bake {frames:,} frames: keys written / every frame",
                         "value": baked[0].keys_kept / baked[0].keys_full, "unit": "ratio", "target": "<= 0.2"})
            rows.append({"benchmark": f"bake {frames:,} frames: max world error (joints)",
                         "value": baked[0].max_world_error * 1000, "unit": "mm", "target": "<= 0.1 mm"})
            rows.append({"benchmark": f"bake {frames:,} frames: animation bytes, every frame / written",
                         "value": every_frame / max(1, len(data) - base), "unit": "x", "target": ">= 5x"})
            rows.append({"benchmark": f"bake {frames:,} frames: file size (mesh {base / 1e6:.2f} MB)",
                         "value": len(data) / 1e6, "unit": "MB", "target": ""})
    return rows


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    for row in run():
        print(f"{row['benchmark']:<60} {row['value']:>12.4g} {row['unit']:<9} {row['target']}")
