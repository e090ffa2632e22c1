"""Contact sheets and GIFs of real .glb files: layout, posing, framing, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import preview_bar_asset as bar_asset
from autorig.errors import AutorigError, MeshError
from autorig.gltf import write_glb
from autorig.preview import Camera, render, render_contact_sheet, render_gif
from autorig.preview.sheet import CLIP_HEADER, HEADER, frame_cameras, load_posable
from test_preview_encode import decode_gif, decode_png

MESHES = Path(__file__).resolve().parents[2] / "meshes"


@pytest.fixture(scope="module")
def bar_glb(tmp_path_factory):
    return write_glb(bar_asset.asset(), tmp_path_factory.mktemp("preview") / "bar.glb")


def test_sheet_size_and_summary(bar_glb, tmp_path):
    out = tmp_path / "sheet.png"
    info = render_contact_sheet(bar_glb, out, frames=4, size=64)
    img = decode_png(out.read_bytes())
    assert img.shape == (HEADER + CLIP_HEADER + 2 * 64, 4 * 64, 3)
    assert info["width"] == 4 * 64 and info["height"] == img.shape[0]
    assert info["clips"] == ["bend"] and info["frames"] == 4
    assert info["vertices"] == 16 and info["triangles"] == 24


def test_pose_is_the_skinned_clip(bar_glb):
    posable = load_posable(bar_glb)
    clip = posable.clip("bend")
    assert (clip.start, clip.end) == (0.0, 1.0)
    poses = posable.pose(clip, np.array([0.0, 1.0]))
    rest = posable.vertices
    np.testing.assert_allclose(poses[0], rest, atol=1e-6)
    # At the end the upper box (vertices 8..15) is turned 90 degrees about +Z round the
    # elbow at (0, 0.5, 0): (x, y, z) -> (-(y - 0.5), 0.5 + x, z).
    upper = rest[8:]
    expected = np.stack([-(upper[:, 1] - 0.5), 0.5 + upper[:, 0], upper[:, 2]], axis=1)
    np.testing.assert_allclose(poses[1][8:], expected, atol=1e-6)
    np.testing.assert_allclose(poses[1][:8], rest[:8], atol=1e-6)


def test_cells_show_the_posed_silhouette_where_the_camera_puts_it(bar_glb):
    posable = load_posable(bar_glb)
    clip = posable.clip("bend")
    poses = posable.pose(clip, np.array([0.0, 1.0]))
    cams, follow = frame_cameras(poses, 96)
    assert not follow
    cam = cams["front"][1]
    _, frags = render(poses[1], posable.faces, cam)
    cols = np.nonzero(frags.mask.any(axis=0))[0]
    # Leftmost world x of the bent bar is -0.5 (the tip), rightmost +0.05 (the lower box).
    left = (-0.5 - cam.center[0]) * cam.scale + 48
    right = (0.05 - cam.center[0]) * cam.scale + 48
    assert cols.min() == int(np.ceil(left - 0.5))
    assert cols.max() == int(np.floor(right - 0.5))
    # The fixed camera frames both poses: every frame fits inside the cell.
    for f in range(2):
        s = cams["front"][f].project(poses[f])
        assert s[:, 0].min() >= 0 and s[:, 0].max() <= 96 and s[:, 1].min() >= 0 and s[:, 1].max() <= 96


def test_static_multi_part_mesh_renders_each_part_in_its_colour(tmp_path):
    out = tmp_path / "critter.png"
    info = render_contact_sheet(MESHES / "critter.glb", out, size=128)
    img = decode_png(out.read_bytes()).astype(float) / 255
    assert img.shape == (HEADER + CLIP_HEADER + 128, 2 * 128, 3)  # rest pose: front and side in one row
    assert info["clips"] == [] and info["frames"] == 1
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert ((r > g + 0.2) & (r > b + 0.2)).sum() > 200, "the red shirt is visible"
    assert ((g > r + 0.1) & (g > b + 0.1)).sum() > 200, "the green body is visible"
    assert ((r > 0.8) & (g > 0.8) & (b > 0.75) & (np.abs(r - b) < 0.1)).sum() > 20, "the white eyes are visible"


def test_rendering_is_deterministic(bar_glb, tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    render_contact_sheet(bar_glb, a, size=48)
    render_contact_sheet(bar_glb, b, size=48)
    assert a.read_bytes() == b.read_bytes()


def test_gif_of_a_clip(bar_glb, tmp_path):
    out = tmp_path / "bend.gif"
    info = render_gif(bar_glb, out, fps=10, size=40)
    (w, h), _, frames, delays = decode_gif(out.read_bytes())
    assert (w, h) == (80, 40)
    assert info["frames"] == len(frames) == 11  # 0.0, 0.1, ... 1.0 s
    assert delays == [10] * 11
    assert not np.array_equal(frames[0], frames[-1])


def test_user_errors_are_autorig_errors(bar_glb, tmp_path):
    with pytest.raises(AutorigError, match="no clip 'bnd'") as exc:
        render_contact_sheet(bar_glb, tmp_path / "x.png", anim="bnd")
    assert "bend" in str(exc.value)
    with pytest.raises(MeshError):
        render_contact_sheet(tmp_path / "missing.glb", tmp_path / "x.png")
    with pytest.raises(AutorigError):
        render_contact_sheet(bar_glb, tmp_path / "x.png", frames=0)
    with pytest.raises(AutorigError):
        render_gif(MESHES / "tentacle.glb", tmp_path / "x.gif")  # no animations
    assert not (tmp_path / "x.png").exists()


def test_explicit_frame_numbers(bar_glb, tmp_path):
    info = render_contact_sheet(bar_glb, tmp_path / "f.png", frames=[0, 15, 30, 45], size=40)
    assert info["frames"] == 4 and info["width"] == 4 * 40


def test_parse_frames_option():
    from autorig.preview import parse_frames

    assert parse_frames(None) is None and parse_frames(" ") is None
    assert parse_frames("8") == 8
    assert parse_frames("0, 12,24") == [0.0, 12.0, 24.0]
    assert parse_frames("0:60:15") == [0.0, 15.0, 30.0, 45.0, 60.0]
    for bad in ("x", "0:10", "10:0:1", "0:10:0", "0:inf:1", "0:10:1e-12"):
        with pytest.raises(AutorigError):
            parse_frames(bad)


def test_nan_vertices_draw_nothing():
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 1, 3]])
    cam = Camera.view("front", (0.5, 0.5), 20, 30, 30)
    _, frags = render(verts, faces, cam)
    assert set(np.unique(frags.face)) == {-1, 0}


def test_module_command_line(bar_glb, tmp_path, capsys):
    from autorig.preview.__main__ import main

    sheet, gif = tmp_path / "s.png", tmp_path / "s.gif"
    assert main([str(bar_glb), "-o", str(sheet), "--frames", "0:30:10", "--size", "40", "--gif", str(gif)]) == 0
    assert decode_png(sheet.read_bytes()).shape == (HEADER + CLIP_HEADER + 80, 4 * 40, 3)
    assert decode_gif(gif.read_bytes())[0] == (80, 40)
    assert main([str(bar_glb), "-o", str(sheet), "--anim", "nope"]) == 2
    assert "no clip 'nope'" in capsys.readouterr().err
