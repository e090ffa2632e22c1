"""Command definitions. Each command imports what it needs lazily and calls the pipeline."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from autorig import __version__

app = typer.Typer(
    name="autorig",
    help="Declarative autorigger for game characters: YAML rig spec in, skinned and baked glTF out.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"autorig {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """autorig: build rigs from specs, bind meshes, bake clips to game-ready glTF."""


@app.command("graph")
def graph_command(
    file: Path = typer.Argument(..., help="A saved graph (.json) or a rig spec (.yaml)."),
    format: str = typer.Option("dot", "--format", "-f", help="dot (Graphviz) or json."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Write here instead of stdout."),
) -> None:
    """Draw an evaluation graph (nodes, plugs, connections), like Maya's node editor."""
    from autorig.errors import AutorigError
    from autorig.graph import Graph

    if format not in ("dot", "json"):
        raise AutorigError(f"--format must be dot or json, not {format!r}")
    if file.suffix.lower() in (".yaml", ".yml"):
        from autorig.pipeline import compile_spec

        graph = compile_spec(file).graph
    else:
        try:
            text = file.read_text(encoding="utf-8")
        except OSError as e:
            raise AutorigError(f"{file}: cannot read: {e.strerror}") from None
        graph = Graph.from_json(text)
    text = graph.to_dot() if format == "dot" else graph.to_json()
    _emit(text, output)


def _emit(text: str, output: Optional[Path]) -> None:
    if output is None:
        sys.stdout.write(text)
    else:
        from autorig.outputs import write_text_atomic

        write_text_atomic(output, text)


# ----------------------------------------------------------------------------- shared helpers


class _Progress:
    """A progress bar on stderr for long work; silent with --quiet or when stderr is not a terminal."""

    def __init__(self, total: int, label: str, quiet: bool):
        self.enabled = not quiet and sys.stderr.isatty()
        self.total, self.done, self.label = max(1, total), 0, label

    def advance(self, n: int) -> None:
        self.done += n
        if self.enabled:
            width = 30
            filled = int(width * self.done / self.total)
            sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def _say(quiet: bool):
    def say(message: str) -> None:
        if not quiet:
            typer.echo(f"autorig: {message}", err=True)
    return say


def _emit_json(data, *, compact: bool = False) -> None:
    from autorig.outputs import dumps_json

    sys.stdout.write(dumps_json(data, compact=compact))


def _default_output(spec_name: str) -> Path:
    return Path("out") / f"{spec_name}.glb"


class _Output:
    """The file a command writes. If the command fails, an older file at that path is removed, so a
    pipeline never picks up a stale result (the new file itself is only ever renamed into place whole)."""

    def __init__(self, explicit: Optional[Path]):
        self.path = explicit

    def __enter__(self) -> "_Output":
        return self

    def __exit__(self, kind, _value, _tb) -> bool:
        if kind is not None and self.path is not None and kind is not KeyboardInterrupt:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
        return False


def _parse_frames(text: str) -> list[float]:
    from autorig.anim.frames import frame_range
    from autorig.errors import AutorigError

    frames: list[float] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if ":" in part:  # start:stop[:step], inclusive
            bits = part.split(":")
            try:
                if len(bits) > 3:
                    raise ValueError
                start, stop = float(bits[0]), float(bits[1])
                step = float(bits[2]) if len(bits) > 2 else 1.0
            except ValueError:
                raise AutorigError(f"--frames: cannot read {part!r}; write e.g. 0,10,20 or 0:30:5") from None
            frames.extend(frame_range(start, stop, step, part))
            continue
        try:
            frames.append(float(part))
        except ValueError:
            raise AutorigError(f"--frames: {part!r} is not a frame number; write e.g. 0,10,20") from None
    if not frames:
        raise AutorigError("--frames: give at least one frame, e.g. 0,10,20")
    return frames


# ----------------------------------------------------------------------------- spec commands


@app.command("validate")
def validate_command(spec: Path = typer.Argument(..., help="Rig spec (.yaml)."),
                     json_out: bool = typer.Option(False, "--json", help="Print a JSON summary.")) -> None:
    """Check a rig spec: every problem at once as FILE:LINE:COL, exit 2 if any; also compiles the rig."""
    from autorig.pipeline import compile_spec

    rig = compile_spec(spec)
    summary = {"spec": str(spec), "ok": True, "joints": len(rig.deform_joints),
               "components": len(rig.spec.components), "channels": len(rig.channels),
               "nodes": len(rig.graph.nodes())}
    if json_out:
        _emit_json(summary)
    else:
        typer.echo(f"{spec}: ok ({summary['joints']} joints, {summary['components']} components, "
                   f"{summary['channels']} channels, {summary['nodes']} graph nodes)")


@app.command("channels")
def channels_command(spec: Path = typer.Argument(..., help="Rig spec (.yaml)."),
                     json_out: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """List every animatable channel as component.control.attribute, with type, default and limits."""
    from autorig.pipeline import compile_spec

    rig = compile_spec(spec)
    rows = [c.describe() for c in rig.channels.values()]
    if json_out:
        _emit_json({"spec": str(spec), "channels": rows})
        return
    for row in rows:
        limits = ""
        if "min" in row or "max" in row:
            limits = f"  [{row.get('min', '-inf')}, {row.get('max', 'inf')}]"
        unit = " deg" if row.get("unit") == "degrees" else ""
        typer.echo(f"{row['name']:<40} {row['type']:<8} default {row['default']}{unit}{limits}")


@app.command("schema")
def schema_command(clip: bool = typer.Option(False, "--clip", help="The clip format's schema instead of the spec's."),
                   output: Optional[Path] = typer.Option(None, "-o", "--output", help="Write here.")) -> None:
    """Print the JSON Schema of the rig spec (or, with --clip, of the clip format) for editors."""
    from autorig.outputs import dumps_json

    if clip:
        from autorig.anim.clip import clip_json_schema

        schema = clip_json_schema()
    else:
        from autorig.spec.loader import spec_json_schema

        schema = spec_json_schema()
    _emit(dumps_json(schema), output)


# ----------------------------------------------------------------------------- build and bake


def _build_summary(character, output: Path | None, seconds: float) -> dict:
    rig = character.rig
    summary = {
        "character": character.name,
        "profile": character.profile.name,
        "rig": {"joints": len(rig.deform_joints), "controls": len(rig.graph.nodes("transform")),
                "channels": len(rig.channels), "nodes": len(rig.graph.nodes())},
        "shadow_joints": list(character.shadow.names),
        "notes": character.notes,
        "seconds": round(seconds, 3),
    }
    if output is not None:
        summary["output"] = str(output)
        summary["bytes"] = output.stat().st_size
    if character.binding is not None:
        summary["mesh"] = {"vertices": int(character.mesh.vertex_count), "triangles": int(character.mesh.face_count)}
        summary["weights"] = character.binding.report
    return summary


def _validate_output(path: Path, say) -> dict | None:
    """Run the Khronos validator when node and its package are installed; its counts go in the summary."""
    from autorig.gltf.validator import node_tools_missing_reason, validate

    if node_tools_missing_reason():
        return None
    report = validate(path)
    issues = report.report.get("issues", {})
    counts = {k: issues.get(k, 0) for k in ("numErrors", "numWarnings", "numInfos", "numHints")}
    say(f"glTF validator: {counts['numErrors']} errors, {counts['numWarnings']} warnings")
    return counts


@app.command("build")
def build_command(
    spec: Path = typer.Argument(..., help="Rig spec (.yaml)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Output .glb (default out/NAME.glb)."),
    profile: Optional[str] = typer.Option(None, "--profile", help="generic, unity, unreal or godot "
                                                                  "(default: the spec's shadow.profile)."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary (the build report) on stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress messages."),
    check: bool = typer.Option(False, "--validate", help="Run the Khronos glTF validator on the result."),
) -> None:
    """Build the skinned character in its bind pose and write a game-ready .glb with a build report."""
    _produce(spec, [], output, profile, 0.1, json_out, quiet, check)


def _produce(spec: Optional[Path], anim: list[Path], output: Optional[Path], profile: Optional[str],
             tolerance: float, json_out: bool, quiet: bool, check: bool) -> None:
    """Build a character, bake its clips (if any), write the .glb and report: `build` and `bake`."""
    import time

    from autorig.anim.clip import load_clip
    from autorig.gltf.write import write_glb
    from autorig.pipeline.character import bake_clips, build_character, character_asset

    t0 = time.perf_counter()
    say = _say(quiet or json_out)
    with _Output(output) as target:
        clips = [load_clip(p) for p in anim]
        spec_path = _resolve_spec(spec, clips)
        character = build_character(spec_path, profile_name=profile, progress=say)
        target.path = out = output or _default_output(character.name)
        baked, bake_seconds = [], 0.0
        if clips:
            bar = _Progress(sum(c.clip.frame_count for c in clips), "baking", quiet or json_out)
            t_bake = time.perf_counter()
            baked = bake_clips(character, clips, tolerance, progress=bar.advance)
            bar.close()
            bake_seconds = time.perf_counter() - t_bake
        say(f"writing {out}")
        write_glb(character_asset(character, baked), out)
    summary = _build_summary(character, out, time.perf_counter() - t0)
    if baked:
        from autorig.shadow.skeleton import animation_name

        summary["clips"] = [{"name": b.name, "animation": animation_name(character.profile, b.name, b.loop),
                             "frames": b.frame_count, "fps": b.fps, "loop": b.loop,
                             "keys_every_frame": b.keys_full, "keys_written": b.keys_kept,
                             "max_world_error_mm": round(b.max_world_error * 1000, 6),
                             "max_shear_error_mm": round(b.max_shear_error * 1000, 6)} for b in baked]
        summary["bake_seconds"] = round(bake_seconds, 3)
    if check:
        summary["validator"] = _validate_output(out, say)
    if json_out:
        _emit_json(summary)
    elif not quiet:
        _print_build(summary)
    if check and summary["validator"] and summary["validator"]["numErrors"]:
        raise RuntimeError(f"{out}: the Khronos glTF validator found {summary['validator']['numErrors']} errors "
                           "in a file autorig wrote (a bug in autorig; the file is kept for the report)")
    if not json_out and not quiet:
        for c in summary.get("clips", []):
            ratio = c["keys_every_frame"] / max(1, c["keys_written"])
            typer.echo(f"  clip {c['name']}: {c['frames']} frames, {c['keys_written']} keys "
                       f"({ratio:.1f}x fewer than every frame), max error {c['max_world_error_mm']} mm")


def _print_build(summary: dict) -> None:
    rig = summary["rig"]
    typer.echo(f"{summary['character']}: {rig['joints']} rig joints, {len(summary['shadow_joints'])} game joints, "
               f"{rig['channels']} channels, {rig['nodes']} graph nodes")
    if "mesh" in summary:
        w = summary["weights"]
        typer.echo(f"  mesh: {summary['mesh']['vertices']} vertices, {summary['mesh']['triangles']} triangles; "
                   f"weights by {w.get('method')}, up to {w.get('max_influences')} influences")
    for note in summary["notes"]:
        typer.echo(f"  note: {note}")
    if "output" in summary:
        typer.echo(f"  wrote {summary['output']} ({summary['bytes']} bytes) in {summary['seconds']} s")


def _resolve_spec(spec: Optional[Path], clips: list) -> Path:
    from autorig.errors import AutorigError

    if spec is not None:
        return spec
    named = {str(c.rig_path()) for c in clips if c.rig_path() is not None}
    if not named:
        raise AutorigError("no rig spec given and the clip does not name one; pass SPEC or add \"rig\" to the clip")
    if len(named) > 1:
        raise AutorigError(f"the clips name different rigs ({', '.join(sorted(named))}); pass SPEC")
    return Path(named.pop())


@app.command("bake")
def bake_command(
    spec: Optional[Path] = typer.Argument(None, help="Rig spec (.yaml); optional when the clip names its rig."),
    anim: list[Path] = typer.Option(..., "--anim", "-a", help="A clip (.json); repeat for several clips."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Output .glb (default out/NAME.glb)."),
    tolerance: float = typer.Option(0.1, "--tolerance", help="Key reduction tolerance at joint positions, in "
                                                             "millimetres (0 keeps every frame)."),
    profile: Optional[str] = typer.Option(None, "--profile", help="generic, unity, unreal or godot."),
    json_out: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress output."),
    check: bool = typer.Option(False, "--validate", help="Run the Khronos glTF validator on the result."),
) -> None:
    """Evaluate clips on the rig and bake them onto the game skeleton: one glTF animation per clip."""
    _produce(spec, anim, output, profile, tolerance, json_out, quiet, check)


@app.command("pose")
def pose_command(
    spec: Path = typer.Argument(..., help="Rig spec (.yaml)."),
    frames: str = typer.Option("0", "--frames", help="Frames, e.g. 0,10,20 or 0:30:5."),
    anim: Optional[Path] = typer.Option(None, "--anim", "-a", help="A clip (.json); default: the rest pose."),
    joints: str = typer.Option("shadow", "--joints", help="shadow, deform or all."),
) -> None:
    """Joint world matrices from the rig's own evaluation, as JSON (row-major 4x4 per frame)."""
    from autorig.errors import AutorigError
    from autorig.pipeline.character import build_character
    from autorig.pipeline.pose import pose_json

    if joints not in ("shadow", "deform", "all"):
        raise AutorigError(f"--joints must be shadow, deform or all, not {joints!r}")
    character = build_character(spec, with_mesh=False)
    clip = None
    if anim is not None:
        from autorig.anim.clip import check_clip, load_clip

        clip = load_clip(anim)
        check_clip(clip, character.rig.channels)
    _emit_json(pose_json(character, clip.clip if clip else None, _parse_frames(frames), joints), compact=True)


clip_app = typer.Typer(help="Animation clip files.", no_args_is_help=True)
app.add_typer(clip_app, name="clip")


@clip_app.command("new")
def clip_new_command(
    spec: Path = typer.Argument(..., help="Rig spec (.yaml)."),
    output: Path = typer.Option(..., "-o", "--output", help="Clip file to write (.json)."),
    name: Optional[str] = typer.Option(None, "--name", help="Clip name (default: the file's stem)."),
    frames: str = typer.Option("0,30", "--frames", help="First and last frame, e.g. 0,30."),
    fps: float = typer.Option(30.0, "--fps", help="Frames per second."),
) -> None:
    """Write a clip template with every channel of the rig keyed once at its default."""
    import os

    from autorig.anim.clip import template
    from autorig.errors import AutorigError
    from autorig.outputs import dumps_json, write_text_atomic
    from autorig.pipeline import compile_spec

    rig = compile_spec(spec)
    first_last = _parse_frames(frames)
    if len(first_last) != 2 or first_last[1] < first_last[0]:
        raise AutorigError("--frames: give the first and last frame, e.g. 0,30")
    rel = os.path.relpath(spec.resolve(), output.resolve().parent)
    doc = template(name or output.stem, rig.channels, rig=Path(rel).as_posix(), fps=fps,
                   frames=(int(first_last[0]), int(first_last[1])))
    write_text_atomic(output, dumps_json(doc))
    typer.echo(f"wrote {output} ({len(doc['channels'])} channels)")


@app.command("weights")
def weights_command(spec: Path = typer.Argument(..., help="Rig spec (.yaml)."),
                    json_out: bool = typer.Option(False, "--json", help="Print the report as JSON."),
                    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress messages.")) -> None:
    """Bind the mesh and print the weights report (influences, smoothness, deformation quality)."""
    from autorig.errors import AutorigError
    from autorig.pipeline.character import build_character, weights_report

    character = build_character(spec, progress=_say(quiet or json_out))
    if character.binding is None:
        raise AutorigError(f"{spec}: the spec names no mesh, so there is nothing to weight")
    report = weights_report(character)
    if json_out:
        _emit_json(report)
        return
    _print_weights(report)


def _print_weights(report: dict) -> None:
    typer.echo(f"method {report.get('method')}, {report.get('vertices')} vertices, "
               f"max influences {report.get('max_influences')}")
    influences = report.get("influences", {})
    if influences:
        typer.echo(f"  influences used: max {influences.get('max')}, mean {influences.get('mean')}")
    typer.echo(f"  fallback vertices: {report.get('fallback_vertices')}, smoothness: {report.get('smoothness')}")
    for name, row in report.get("poses", {}).items():
        typer.echo(f"  pose {name}: volume {row.get('volume_change_percent')}%, worst stretch "
                   f"{row.get('worst_edge_stretch')}, flipped {row.get('flipped_triangles')}")
    for name, row in sorted(report.get("joints", {}).items()):
        count = row.get("vertices") if isinstance(row, dict) else row
        typer.echo(f"  {name:<28} {count}")


@app.command("preview")
def preview_command(
    glb: Path = typer.Argument(..., help="A .glb written by autorig."),
    output: Path = typer.Option(..., "-o", "--output", help="Contact sheet (.png), or an animation (.gif) of "
                                                            "one clip."),
    anim: Optional[str] = typer.Option(None, "--anim", help="Only this animation (default: every one)."),
    frames: Optional[str] = typer.Option(None, "--frames", help="Frames to show, e.g. 0,10,20."),
    size: int = typer.Option(192, "--size", help="Pixels per view."),
) -> None:
    """Render a shaded contact sheet (front and side views) of a .glb in software, or a short GIF."""
    from autorig.preview import parse_frames, render_contact_sheet, render_gif

    if output.suffix.lower() == ".gif":
        render_gif(glb, output, anim=anim, size=size)
    else:
        render_contact_sheet(glb, output, anim=anim, frames=parse_frames(frames), size=size)
    typer.echo(f"wrote {output}")


@app.command("match")
def match_command(
    spec: Path = typer.Argument(..., help="Rig spec (.yaml)."),
    anim: Path = typer.Option(..., "--anim", "-a", help="The clip to rewrite."),
    component: str = typer.Option(..., "--component", help="The ikfk_arm component to match."),
    to: str = typer.Option(..., "--to", help="ik or fk: the mode to switch to."),
    frame: float = typer.Option(..., "--frame", help="The frame where the switch happens."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Write here (default: overwrite the clip)."),
) -> None:
    """Rewrite a clip so switching IK/FK at a frame leaves the arm's pose unchanged."""
    from autorig.anim.clip import load_clip
    from autorig.anim.matching import match_clip_file
    from autorig.pipeline import compile_spec

    rig = compile_spec(spec)
    target = output or anim
    match_clip_file(rig, load_clip(anim), component, to, frame, target)
    typer.echo(f"wrote {target}")
