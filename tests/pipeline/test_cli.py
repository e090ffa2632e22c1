"""The command line as a pipeline calls it: exit codes, errors without tracebacks, no partial outputs."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from autorig.cli import main

DATA = Path(__file__).parent / "data"
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture()
def work(tmp_path):
    """A copy of the test spec and clips whose mesh path points at the repository's mesh."""
    spec = (DATA / "fk_tentacle.yaml").read_text().replace("../../../meshes/", f"{REPO}/meshes/")
    (tmp_path / "fk_tentacle.yaml").write_text(spec)
    for clip in ("sway.json", "reach.json"):
        shutil.copy(DATA / clip, tmp_path / clip)
    return tmp_path


def run(args, cwd):
    return subprocess.run([sys.executable, "-m", "autorig", *args], cwd=cwd, capture_output=True, text=True)


def test_bake_with_clip_only_writes_a_file_and_json_summary(work):
    proc = run(["bake", "--anim", "sway.json", "--anim", "reach.json", "-o", "out/t.glb", "--json"], work)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["character"] == "fk_tentacle"
    assert [c["name"] for c in summary["clips"]] == ["sway", "reach"]
    assert [c["animation"] for c in summary["clips"]] == ["sway", "reach"]  # the generic profile renames nothing
    for clip in summary["clips"]:
        assert 0 <= clip["max_world_error_mm"] <= 0.1
        assert clip["max_shear_error_mm"] == 0.0  # shadow.scale: leaf (the default): no local needs shear
        assert clip["keys_written"] <= clip["keys_every_frame"]
    assert (work / "out" / "t.glb").stat().st_size == summary["bytes"]


def test_godot_profile_json_names_the_animation_as_written(work):
    clip = json.loads((work / "sway.json").read_text())
    clip["loop"] = True
    (work / "sway.json").write_text(json.dumps(clip))
    proc = run(["bake", "--anim", "sway.json", "--profile", "godot", "-o", "out/g.glb", "--json"], work)
    assert proc.returncode == 0, proc.stderr
    (entry,) = json.loads(proc.stdout)["clips"]
    assert entry["name"] == "sway" and entry["loop"] is True and entry["animation"] == "sway_loop"
    from autorig.gltf.read import read_glb

    assert [a.name for a in read_glb(work / "out" / "g.glb").animations] == ["sway_loop"]
    assert not list((work / "out").glob(".*tmp"))  # no temporary left behind


def test_bad_clip_is_exit_2_with_positions_and_no_output(work):
    bad = json.loads((work / "sway.json").read_text())
    bad["channels"]["tentacle.tentacle_02.rotat"] = bad["channels"].pop("tentacle.tentacle_02.rotate")
    (work / "bad.json").write_text(json.dumps(bad, indent=1))
    (work / "out").mkdir()
    (work / "out" / "bad.glb").write_bytes(b"stale")
    proc = run(["bake", "fk_tentacle.yaml", "--anim", "bad.json", "-o", "out/bad.glb"], work)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    line = [ln for ln in proc.stderr.splitlines() if "rotat" in ln][0]
    assert line.startswith("bad.json:") and "did you mean 'tentacle.tentacle_02.rotate'" in line
    file, lineno, col = line.split(":")[:3]
    text = (work / "bad.json").read_text().splitlines()
    assert "tentacle.tentacle_02.rotat" in text[int(lineno) - 1][int(col) - 1:]
    assert not (work / "out" / "bad.glb").exists()


def test_bad_spec_is_exit_2_with_file_line_col(work):
    spec = (work / "fk_tentacle.yaml").read_text().replace("type: fk_chain", "type: fk_chian")
    (work / "broken.yaml").write_text(spec)
    proc = run(["validate", "broken.yaml"], work)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("broken.yaml:")


def test_failed_bake_leaves_no_output_not_even_a_stale_one(work, monkeypatch, capsys):
    out = work / "out" / "t.glb"
    out.parent.mkdir()
    out.write_bytes(b"previous")
    import autorig.gltf.write as write

    def explode(*_a, **_k):
        raise RuntimeError("simulated failure while encoding")

    monkeypatch.setattr(write, "glb_bytes", explode)
    monkeypatch.chdir(work)
    code = main(["bake", "fk_tentacle.yaml", "--anim", "sway.json", "-o", str(out), "--quiet"])
    assert code == 1  # an internal error, not bad input
    assert not out.exists()  # the previous run's file is gone: a pipeline cannot mistake it for this run's
    assert not list(out.parent.glob(".*tmp"))
    assert "internal error" in capsys.readouterr().err


def test_channels_pose_schema_and_clip_template(work):
    proc = run(["channels", "fk_tentacle.yaml", "--json"], work)
    assert proc.returncode == 0
    names = [c["name"] for c in json.loads(proc.stdout)["channels"]]
    assert "tentacle.tentacle_03.rotate" in names and "world.root.global_scale" in names
    proc = run(["clip", "new", "fk_tentacle.yaml", "-o", "new.json"], work)
    assert proc.returncode == 0, proc.stderr
    template = json.loads((work / "new.json").read_text())
    assert set(template["channels"]) == set(names) and template["rig"] == "fk_tentacle.yaml"
    proc = run(["bake", "--anim", "new.json", "-o", "out/new.glb", "--quiet"], work)  # the template bakes
    assert proc.returncode == 0, proc.stderr
    proc = run(["pose", "fk_tentacle.yaml", "--anim", "sway.json", "--frames", "0,30", "--joints", "deform"], work)
    doc = json.loads(proc.stdout)
    assert doc["frames"] == [0.0, 30.0] and len(doc["joints"]["tentacle_08"]["world"][1]) == 16
    assert run(["schema"], work).returncode == 0
    assert "autorig clip" in run(["schema", "--clip"], work).stdout


def test_version_and_fast_help(work):
    proc = run(["--version"], work)
    assert proc.returncode == 0 and proc.stdout.startswith("autorig ")
    code = subprocess.run([sys.executable, "-c", "import sys, autorig.cli; "
                           "print('numpy' in sys.modules, 'autorig.graph' in sys.modules)"],
                          capture_output=True, text=True).stdout.split()
    assert code == ["False", "False"]  # --help imports nothing heavy


def test_clips_that_would_share_an_animation_name_are_refused_naming_both(work):
    looping = json.loads((work / "sway.json").read_text())
    looping["loop"] = True
    (work / "sway.json").write_text(json.dumps(looping))
    other = json.loads((work / "reach.json").read_text())
    other["name"] = "sway_loop"
    (work / "reach.json").write_text(json.dumps(other))
    proc = run(["bake", "--anim", "sway.json", "--anim", "reach.json", "--profile", "godot", "-o", "out/g.glb"], work)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "'sway_loop' from 'sway' (looping: the godot profile writes it as 'sway_loop') and 'sway_loop'" \
        in proc.stderr
    assert not (work / "out" / "g.glb").exists()
    # the generic profile renames nothing: the same clips bake
    proc = run(["bake", "--anim", "sway.json", "--anim", "reach.json", "-o", "out/g.glb"], work)
    assert proc.returncode == 0, proc.stderr


def test_frame_ranges_are_read_or_refused_clearly():
    from autorig.cli.app import _parse_frames
    from autorig.errors import AutorigError

    assert _parse_frames("0:10:5") == [0.0, 5.0, 10.0]
    assert _parse_frames("0, 2:3:0.5") == [0.0, 2.0, 2.5, 3.0]
    assert _parse_frames("0:3") == [0.0, 1.0, 2.0, 3.0]            # step 1 by default, stop included
    for bad, says in [("0:10:0", "step above 0"), ("10:0", "start <= stop"), ("0:10:-1", "step above 0"),
                      ("0:inf", "start <= stop"), ("0:1:2:3", "cannot read"), ("0:10:1e-12", "at most 1,000,000")]:
        with pytest.raises(AutorigError, match=says):
            _parse_frames(bad)


def test_a_zero_frame_step_is_a_clear_error_not_a_traceback(work):
    proc = run(["pose", "fk_tentacle.yaml", "--frames", "0:10:0"], work)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "step above 0" in proc.stderr
