"""The learnt material in the user's own assets: a Mitsuba scene file with a BSDF replaced, any mesh with UVs under
an environment map, the `--mitsuba-xml` fragment, and the time schedule of `ndae render`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_on_one_core

from ndae.export.exr import frame_name, read_frame, write_frame, write_manifest
from ndae.pipeline.cli import main
from ndae.pipeline.svbrdf import frame_schedule
from ndae.renderer import SvbrdfMaps

mi = pytest.importorskip("mitsuba")

SCENE = """<scene version="3.0.0">
    <integrator type="direct"/>
    <bsdf type="diffuse" id="mat"><rgb name="reflectance" value="{ball}"/></bsdf>
    <shape type="sphere" id="ball"><ref id="mat"/></shape>
    <shape type="rectangle" id="floor">
        <transform name="to_world"><scale value="4"/><translate z="-1"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>
    </shape>
    {extra}
    <emitter type="point"><point name="position" x="1" y="-2" z="3"/><rgb name="intensity" value="30"/></emitter>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0,-5,1.5" target="0,0,0" up="0,0,1"/></transform>
        <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="30"/></film>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
    </sensor>
</scene>
"""


def coloured_maps(size: int, rgb) -> SvbrdfMaps:
    return SvbrdfMaps(
        np.broadcast_to(np.asarray(rgb, np.float32), (size, size, 3)).copy(),
        np.full((size, size, 3), 0.02, np.float32),
        np.full((size, size, 2), 0.6, np.float32),
        np.zeros((size, size), np.float32),
    )


@pytest.fixture(scope="module")
def red_to_blue(tmp_path_factory) -> Path:
    """An export folder of 3 frames whose diffuse albedo goes red -> grey -> blue."""
    folder = tmp_path_factory.mktemp("export")
    colours = [(0.8, 0.15, 0.1), (0.4, 0.4, 0.4), (0.1, 0.15, 0.8)]
    for i, c in enumerate(colours):
        write_frame(folder / frame_name(i), coloured_maps(8, c))
    frames = [{"file": frame_name(i), "time": float(t)} for i, t in enumerate([0.0, 1.0, 4.0])]
    write_manifest(folder, {"size": 8, "frames": frames, "light_intensity": 1.0})
    return folder


@pytest.fixture(scope="module")
def variant():
    from ndae.scenes.variants import pick_variant

    return pick_variant(quiet=True)


def test_frame_schedule_follows_time_and_loops():
    times = [0.0, 1.0, 4.0]  # key frames: uneven times
    np.testing.assert_array_equal(frame_schedule(times, None), [0, 1, 2])
    np.testing.assert_array_equal(frame_schedule(times, 5), [0, 1, 1, 2, 2])  # t = 0, 1, 2, 3, 4
    np.testing.assert_array_equal(frame_schedule(times, None, loop=True), [0, 1, 2, 1])
    np.testing.assert_array_equal(frame_schedule([0.0, 1.0], 2, loop=True), [0, 1])


def test_scene_file_bsdf_replaced_follows_the_albedo_and_leaves_the_rest(red_to_blue, variant, tmp_path):
    from ndae.scenes.user import load_user_scene

    scene = tmp_path / "scene.xml"
    scene.write_text(SCENE.format(ball="0.5", extra=""))
    other = tmp_path / "other.xml"
    other.write_text(SCENE.format(ball="0.05", extra=""))
    original = np.asarray(mi.render(mi.load_file(str(scene)), seed=3), np.float32)[..., :3]
    darker = np.asarray(mi.render(mi.load_file(str(other)), seed=3), np.float32)[..., :3]
    ball = np.abs(original - darker).sum(-1) > 0  # where the sphere's material shows (the rest is bit-equal)
    assert 0.05 < ball.mean() < 0.6
    red, blue = (read_frame(red_to_blue / frame_name(i)) for i in (0, 2))
    by_bsdf = load_user_scene(scene, "mat", red)
    by_shape = load_user_scene(scene, "ball", red)
    assert by_bsdf.res == (40, 30)
    for maps, warm in ((red, True), (blue, False)):
        img = by_bsdf.render(maps, seed=3)
        assert img.shape == (30, 40, 3)
        r, _, b = img[ball].mean(0)
        assert (r > 2 * b) if warm else (b > 2 * r)
        np.testing.assert_allclose(img[~ball], original[~ball], atol=1e-6)  # the rest of the scene is untouched
        np.testing.assert_allclose(by_shape.render(maps, seed=3), img, rtol=1e-5, atol=1e-7)  # by the shape's id
    # --res and --spp override the scene's own
    small = load_user_scene(scene, "mat", red, spp=2, res=(20, 16))
    assert small.res == (20, 16) and small.render(red).shape == (16, 20, 3)


def test_scene_file_errors_are_one_line(red_to_blue, variant, tmp_path, capsys):
    import trimesh

    box = trimesh.creation.box()
    box.export(tmp_path / "box.ply")  # no UVs
    cases = {
        "no_such_id": (SCENE.format(ball="0.5", extra=""), "nope", "no BSDF or shape with id 'nope' (ids there: "),
        "bad_plugin": (  # Mitsuba's own message, at the user's line (the replaced BSDF kept the line count)
            SCENE.format(ball="0.5", extra='<shape type="spherex"/>'),
            "mat",
            'bad_plugin.xml (line 9, col 6): failed to instantiate shape plugin of type "spherex"',
        ),
        "not_xml": ("<scene version='3.0.0'><shape>", "mat", "not a valid XML scene file"),
        "no_uvs": (
            SCENE.format(
                ball="0.5",
                extra='<shape type="ply" id="box"><string name="filename" value="box.ply"/><ref id="mat"/></shape>',
            ),
            "box",
            "shape 'box' is a mesh without UVs",
        ),
    }
    for name, (text, target, expected) in cases.items():
        scene = tmp_path / f"{name}.xml"
        scene.write_text(text)
        out = tmp_path / name / "r.mp4"
        code = main(["render", str(red_to_blue), "--scene", str(scene), "--bsdf", target, "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and expected in err and str(scene) in err and err.count("\n") == 1, (name, err)
        assert not out.parent.exists()
    for args, expected in [
        (["--scene", str(tmp_path / "none.xml"), "--bsdf", "mat"], "no such scene file"),
        (["--scene", "teaser", "--bsdf", "mat"], "--bsdf applies to a scene file"),
        (["--scene", str(tmp_path / "no_such_id.xml")], "name the BSDF"),
        (["--envmap", "x.exr"], "--envmap lights a --mesh render"),
    ]:
        assert main(["render", str(red_to_blue), *args, "--out", str(tmp_path / "y.mp4")]) == 2
        err = capsys.readouterr().err
        assert expected in err and err.count("\n") == 1, err
    for bad in ("0", "-2", "nan"):  # a usage error, before any work
        with pytest.raises(SystemExit) as exit_:
            main(["render", str(red_to_blue), "--mesh", "m.obj", "--uv-scale", bad, "--out", str(tmp_path / "z.mp4")])
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and "--uv-scale: must be a positive number" in err and err.count("\n") == 1


def uv_sphere(path: Path) -> Path:
    import trimesh

    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[24, 24])
    v = mesh.vertices
    uv = np.stack(
        [np.arctan2(v[:, 0], v[:, 2]) / (2 * np.pi) + 0.5, 1 - np.arccos(np.clip(v[:, 1], -1, 1)) / np.pi], -1
    )
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv)
    mesh.export(path)
    return path


def test_mesh_with_an_envmap_is_lit_by_it(red_to_blue, variant, tmp_path):
    import trimesh

    from ndae.scenes.user import SceneError, load_mesh, load_mesh_scene

    obj = uv_sphere(tmp_path / "ball.obj")
    grey = read_frame(red_to_blue / frame_name(1))
    env = np.zeros((16, 32, 3), np.float32)
    env[:8] = 4.0  # the upper hemisphere bright, the lower one black
    mi.Bitmap(env).write(str(tmp_path / "half.exr"))
    mi.Bitmap(np.zeros_like(env)).write(str(tmp_path / "black.exr"))
    lit = load_mesh_scene(obj, grey, (32, 32), 16, envmap=tmp_path / "half.exr").render(grey)
    dark = load_mesh_scene(obj, grey, (32, 32), 16, envmap=tmp_path / "black.exr").render(grey)
    assert lit.shape == (32, 32, 3) and dark.max() < 1e-6 < lit.mean()
    top, bottom = lit[8:14, 10:22].mean(), lit[19:25, 10:22].mean()  # the sphere's upper and lower parts
    assert top > 2 * bottom
    # meshes without UVs are refused: STL (never has them) and a PLY without them
    trimesh.creation.box().export(tmp_path / "box.stl")
    trimesh.creation.box().export(tmp_path / "box.ply")
    with pytest.raises(SceneError, match="no UVs .STL files store none"):
        load_mesh(tmp_path / "box.stl")
    with pytest.raises(SceneError, match="box.ply: the mesh has no UVs"):
        load_mesh(tmp_path / "box.ply")


def test_render_mesh_command_writes_the_clip_with_its_timing(red_to_blue, variant, tmp_path):
    obj = uv_sphere(tmp_path / "ball.obj")
    out = tmp_path / "clip" / "ball.mp4"
    args = ["render", str(red_to_blue), "--mesh", str(obj), "--out", str(out), "--res", "32x24", "--spp", "4"]
    assert main([*args, "--loop", "--fps", "12", "--uv-scale", "2"]) == 0
    info = json.loads(out.with_suffix(".json").read_text())
    assert info["source_frames"] == [0, 1, 2, 1] and info["fps"] == 12 and info["loop"] is True
    assert info["mesh"] == str(obj.resolve()) and info["res"] == [32, 24]
    from ndae.export.media import read_video_frames

    video = read_video_frames(out)
    assert len(video) == 4
    video = video.astype(np.float32)
    assert np.abs(video[1] - video[3]).mean() < 1.5  # the ping-pong shows frame 1 twice (up to H.264's noise)
    assert np.abs(video[0] - video[2]).mean() > 10  # red, then blue


def test_mitsuba_xml_fragment_renders_as_the_python_path(svbrdf_run, variant, tmp_path):
    from ndae.scenes.bsdf import register
    from ndae.scenes.flash import render_flash

    export = tmp_path / "export"
    assert (
        main(["export", str(svbrdf_run), "--out", str(export), "--frames", "2", "--size", "16", "--mitsuba-xml"]) == 0
    )
    fragment = export / "ndae_bsdf.xml"
    text = fragment.read_text()
    assert 'name="frame" value="0000"' in text and str(export.resolve()) in text
    manifest = json.loads((export / "manifest.json").read_text())
    register()
    half = float(np.tan(np.radians(25.0)))
    scene_text = f"""<scene version="3.0.0">
        <include filename="{fragment}"/>
        <integrator type="direct"/>
        <shape type="rectangle"><transform name="to_world"><scale x="{half!r}" y="{half!r}"/></transform>
            <ref id="ndae"/></shape>
        <emitter type="point"><point name="position" x="0.2" y="0.1" z="1"/>
            <float name="intensity" value="{manifest["light_intensity"]!r}"/></emitter>
        <sensor type="perspective"><float name="fov" value="50"/><string name="fov_axis" value="x"/>
            <transform name="to_world"><lookat origin="0,0,1" target="0,0,0" up="0,1,0"/></transform>
            <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/>
                <rfilter type="box"/></film>
            <sampler type="stratified"><integer name="sample_count" value="1"/><boolean name="jitter" value="false"/>
            </sampler></sensor>
    </scene>"""
    for i in (0, 1):
        xml = np.asarray(mi.render(mi.load_string(scene_text, frame=f"{i:04d}")), np.float32)[..., :3]
        maps = read_frame(export / frame_name(i))
        python = render_flash(maps, (0.2, 0.1), manifest["light_intensity"], spp=0)
        np.testing.assert_allclose(xml, python, rtol=1e-4, atol=1e-6)
    frame0 = np.asarray(mi.render(mi.load_string(scene_text, frame="0000")))
    assert np.abs(frame0 - np.asarray(mi.render(mi.load_string(scene_text, frame="0001")))).max() > 1e-4


_ONE_CORE_EXR = """
import sys
import numpy as np
import mitsuba as mi
from ndae.scenes.variants import pick_variant
pick_variant(quiet=True)
mi.Bitmap(np.full((16, 32, 3), 0.25, np.float32)).write(sys.argv[1])
print(float(np.asarray(mi.Bitmap(sys.argv[1])).mean()))
"""


def test_exr_files_are_written_and_read_on_one_core(tmp_path):
    """Mitsuba's EXR reader and writer wait forever on a one-thread pool; the variant chooser gives it two."""
    path = tmp_path / "quarter.exr"
    assert float(run_on_one_core(_ONE_CORE_EXR, str(path)).stdout.split()[-1]) == 0.25
