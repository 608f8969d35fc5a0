"""The learnt material in a user's own assets: a Mitsuba 3 scene file with one BSDF (or one shape's BSDF) replaced by
the ``ndae`` BSDF, or any mesh with UVs framed by an automatic camera under an environment map.

The scene file is edited as text: the replaced element's span is swapped for the ``ndae`` BSDF on the same lines
(``--res`` edits the film the same way), so Mitsuba's own error messages still point at the user's lines. The
textures start as the first frame's maps and are updated in place per frame, as in the teaser scene.
"""

from __future__ import annotations

import dataclasses
import re
import tempfile
import xml.parsers.expat
from pathlib import Path

import numpy as np

from ndae.renderer import SvbrdfMaps


class SceneError(ValueError):
    """A scene file, mesh or environment map that cannot be used; one line naming the file."""


@dataclasses.dataclass
class _Element:
    tag: str
    attrs: dict[str, str]
    start: int  # byte offsets of the element's text in the file
    end: int
    parent: int | None
    children: list[int] = dataclasses.field(default_factory=list)


def _elements(data: bytes, path: Path) -> list[_Element]:
    """Every element of the XML with its byte span (expat reports where each tag starts)."""
    parser = xml.parsers.expat.ParserCreate()
    out: list[_Element] = []
    stack: list[int] = []

    def start(tag, attrs):
        parent = stack[-1] if stack else None
        at = parser.CurrentByteIndex
        head = _tag_end(data, at)
        empty = data[head - 2 : head - 1] == b"/"  # <tag ... />: the start tag is the whole element
        out.append(_Element(tag, attrs, at, head if empty else -1, parent))
        if parent is not None:
            out[parent].children.append(len(out) - 1)
        stack.append(len(out) - 1)

    def end(tag):
        e = out[stack.pop()]
        if e.end < 0:
            e.end = data.index(b">", parser.CurrentByteIndex) + 1

    parser.StartElementHandler, parser.EndElementHandler = start, end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as e:
        raise SceneError(f"{path}: not a valid XML scene file ({e})") from None
    return out


def _tag_end(data: bytes, at: int) -> int:
    """The offset just after the '>' that closes the tag starting at ``at`` ('>' may appear inside quotes)."""
    quote = None
    for i in range(at, len(data)):
        c = data[i : i + 1]
        if quote:
            quote = None if c == quote else quote
        elif c in (b'"', b"'"):
            quote = c
        elif c == b">":
            return i + 1
    raise SceneError("unterminated tag")


def _same_lines(old: bytes, new: str) -> bytes:
    """``new`` on one line, followed by as many newlines as ``old`` spans (line numbers after it stay the same)."""
    return new.encode() + b"\n" * old.count(b"\n")


def _ndae_bsdf_xml(bsdf_id: str, folder: Path, uv_scale: float) -> str:
    """The ``ndae`` BSDF element, textured from the placeholder frame ``folder/frame.exr``."""
    scale = f'<float name="uv_scale" value="{uv_scale!r}"/>' if uv_scale != 1.0 else ""
    return (
        f'<bsdf type="ndae" id="{bsdf_id}"><string name="maps" value="{folder / "frame.exr"}"/>'
        f'<string name="filter_type" value="bilinear"/>{scale}</bsdf>'
    )


def replace_bsdf(xml_text: bytes, path: Path, target: str, folder: Path, uv_scale: float = 1.0) -> tuple[bytes, str]:
    """The scene text with the BSDF whose id is ``target`` (or the BSDF of the shape with that id) replaced by the
    ``ndae`` BSDF; returns (text, the id the ndae BSDF has)."""
    elements = _elements(xml_text, path)
    hits = [e for e in elements if e.attrs.get("id") == target]
    if not hits:
        ids = sorted({e.attrs["id"] for e in elements if "id" in e.attrs and e.tag in ("bsdf", "shape")})
        raise SceneError(f"{path}: no BSDF or shape with id '{target}' (ids there: {', '.join(ids) or 'none'})")
    e = hits[0]
    if e.tag == "bsdf":
        new = _ndae_bsdf_xml(target, folder, uv_scale)
        return xml_text[: e.start] + _same_lines(xml_text[e.start : e.end], new) + xml_text[e.end :], target
    if e.tag != "shape":
        raise SceneError(f"{path}: id '{target}' names a <{e.tag}>, not a <bsdf> or a <shape>")
    bsdf_id = f"{target}_ndae"
    new = _ndae_bsdf_xml(bsdf_id, folder, uv_scale)
    bsdfs = _bsdf_ids(elements)
    own = [
        elements[c]
        for c in e.children
        if elements[c].tag == "bsdf" or (elements[c].tag == "ref" and elements[c].attrs.get("id") in bsdfs)
    ]
    if own:  # the shape's own BSDF (inline or a reference) gives way
        c = own[0]
        return xml_text[: c.start] + _same_lines(xml_text[c.start : c.end], new) + xml_text[c.end :], bsdf_id
    head_end = _tag_end(xml_text, e.start)
    if e.end == head_end:  # <shape ... />
        head = xml_text[e.start : head_end].rstrip(b"/>").rstrip().rstrip(b"/") + b">"
        body = head + new.encode() + b"</shape>"
        return xml_text[: e.start] + body + xml_text[e.end :], bsdf_id
    return xml_text[:head_end] + new.encode() + xml_text[head_end:], bsdf_id


def _bsdf_ids(elements: list[_Element]) -> set[str]:
    return {e.attrs["id"] for e in elements if e.tag == "bsdf" and "id" in e.attrs}


def set_film_size(xml_text: bytes, path: Path, res: tuple[int, int]) -> bytes:
    """The scene text with its (first) sensor's film set to ``res`` = (width, height)."""
    elements = _elements(xml_text, path)
    sensors = [e for e in elements if e.tag == "sensor"]
    films = [elements[c] for s in sensors[:1] for c in s.children if elements[c].tag == "film"]
    if not films:
        raise SceneError(f"{path}: --res needs a <sensor> with a <film> to resize")
    film = films[0]
    edits = []
    for name, value in zip(("width", "height"), res):
        found = [elements[c] for c in film.children if elements[c].attrs.get("name") == name]
        tag = f'<integer name="{name}" value="{value}"/>'
        if found:
            edits.append((found[0].start, found[0].end, _same_lines(xml_text[found[0].start : found[0].end], tag)))
        else:
            at = _tag_end(xml_text, film.start)
            if at == film.end:
                raise SceneError(f"{path}: write the film as <film ...>...</film> to let --res resize it")
            edits.append((at, at, tag.encode()))
    for start, end, text in sorted(edits, reverse=True):
        xml_text = xml_text[:start] + text + xml_text[end:]
    return xml_text


def mitsuba_message(e: Exception, path: Path) -> str:
    """Mitsuba's loading error as one line about the user's file (its lines are the file's lines)."""
    text = " ".join(str(e).split())
    text = re.sub(r"\[[\w.]+:\d+\]\s*", "", text)
    return text.replace("At string", f"at {path.name}").replace("Error while loading string", f"in {path.name}")


class SceneSequence:
    """A loaded scene with the ``ndae`` BSDF; ``render(maps)`` updates its textures and renders one frame."""

    def __init__(self, scene, spp: int | None, keep=None):
        """``keep``: what must live as long as the scene (the temporary folder of its placeholder files)."""
        import mitsuba as mi

        self.scene, self.spp, self._keep = scene, spp, keep
        self.params = mi.traverse(scene)
        prefixes = _ndae_prefixes(self.params)
        if not prefixes:
            raise SceneError("the ndae BSDF's textures were not found in the loaded scene")
        self.prefix = prefixes[0]
        sensor = scene.sensors()[0]
        self.res = tuple(int(v) for v in sensor.film().size())

    def render(self, maps: SvbrdfMaps, seed: int = 0) -> np.ndarray:
        import mitsuba as mi

        from .flash import set_textures

        set_textures(self.params, self.prefix, maps)
        self.params.update()
        image = mi.render(self.scene, seed=seed, spp=self.spp or 0)
        return np.asarray(image, np.float32)[..., :3]


def _ndae_prefixes(params) -> list[str]:
    """The parameter-name prefixes of the ``ndae`` BSDFs in traversed parameters (their alpha_u and normal
    bitmaps; no other BSDF has both)."""
    tail = "alpha_u.data"
    return [k[: -len(tail)] for k in params.keys() if k.endswith(tail) and f"{k[: -len(tail)]}normal.data" in params]


def load_user_scene(
    path: str | Path,
    target: str,
    first: SvbrdfMaps,
    spp: int | None = None,
    res: tuple[int, int] | None = None,
    uv_scale: float = 1.0,
) -> SceneSequence:
    """The user's scene file with ``target`` made of the learnt material (textures sized like ``first``, one
    frame's maps); its sensor, integrator and emitters as they are, ``spp`` / ``res`` overriding."""
    import mitsuba as mi

    from ndae.export.exr import write_frame

    from .bsdf import register

    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SceneError(f"{path}: cannot read the scene file ({e.strerror})") from None
    register()
    tmp = tempfile.TemporaryDirectory(prefix="ndae_scene_")
    folder = Path(tmp.name)
    write_frame(folder / "frame.exr", first)  # the textures start as these maps (sized as every frame)
    text, bsdf_id = replace_bsdf(data, path, target, folder, uv_scale)
    if res is not None:
        text = set_film_size(text, path, res)
    resolver = mi.file_resolver()  # Mitsuba's global one: restored afterwards
    saved = [str(resolver[i]) for i in range(len(resolver))]
    resolver.prepend(str(path.resolve().parent))  # the scene's own relative file names
    try:
        scene = mi.load_string(text.decode())
    except Exception as e:
        raise SceneError(f"{path}: Mitsuba cannot load the scene: {mitsuba_message(e, path)}") from None
    finally:
        resolver.clear()
        for p in saved:
            resolver.append(p)
    _check_uvs(scene, bsdf_id, path, target)
    if not scene.sensors():
        raise SceneError(f"{path}: the scene has no sensor to render from")
    return SceneSequence(scene, spp, keep=tmp)


def _uses(shape, bsdf_id: str) -> bool:
    import mitsuba as mi

    b = shape.bsdf()
    if b is None:
        return False
    return b.id() == bsdf_id or bool(_ndae_prefixes(mi.traverse(b)))  # directly, or inside a twosided, blend, ...


def _check_uvs(scene, bsdf_id: str, path: Path, target: str) -> None:
    users = [s for s in scene.shapes() if _uses(s, bsdf_id)]
    if not users:
        raise SceneError(f"{path}: no shape uses '{target}', so the learnt material would not be seen")
    for s in users:
        if s.is_mesh() and not s.has_vertex_texcoords():
            raise SceneError(
                f"{path}: shape '{s.id()}' is a mesh without UVs where the ndae material goes; the material needs "
                f"texture coordinates"
            )


# -- any mesh, framed automatically


def load_mesh(path: str | Path):
    """A trimesh mesh with UVs from any format trimesh reads; meshes without UVs (STL always) are refused."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{path}: no such mesh file")
    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for unreadable files
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise SceneError(f"{path}: trimesh cannot read the mesh ({why})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise SceneError(f"{path}: no triangles in the file")
    uv = getattr(mesh.visual, "uv", None)
    if uv is None or len(uv) != len(mesh.vertices):
        why = " (STL files store none)" if path.suffix.lower() == ".stl" else ""
        raise SceneError(f"{path}: the mesh has no UVs{why}; the learnt material needs texture coordinates")
    return mesh


def mesh_scene(
    mesh,
    first: SvbrdfMaps,
    res: tuple[int, int],
    spp: int,
    folder: Path,
    envmap: Path | None = None,
    uv_scale: float = 1.0,
) -> dict:
    """A scene dict: the mesh centred in a unit sphere (y up, as OBJ / glTF / Mitsuba's envmap), a camera on +z
    slightly above, the environment map (or a soft key light and a dim sky), the path tracer."""
    from .flash import ndae_bsdf
    from .teaser import path_traced_sensor, soft_lights

    lo, hi = mesh.bounds
    centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
    m = mesh.copy()
    m.apply_translation(-centre)
    m.apply_scale(1.0 / max(radius, 1e-12))
    ply = folder / "mesh.ply"
    m.export(ply)
    scene = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 4},
        "sensor": path_traced_sensor([0.0, 0.9, 3.4], [0, 0, 0], [0, 1, 0], 36, "smaller", res, spp),
        "object": {"type": "ply", "filename": str(ply), "bsdf": ndae_bsdf(first, "bilinear", uv_scale)},
    }
    if envmap is not None:
        scene["environment"] = {"type": "envmap", "filename": str(envmap)}
    else:
        scene.update(soft_lights([-2.5, 3.5, 3.0], [0, 1, 0], 1.5))
    return scene


def load_mesh_scene(
    path: str | Path,
    first: SvbrdfMaps,
    res: tuple[int, int],
    spp: int,
    envmap: str | Path | None = None,
    uv_scale: float = 1.0,
) -> SceneSequence:
    import mitsuba as mi

    from .bsdf import register

    mesh = load_mesh(path)
    if envmap is not None:
        envmap = Path(envmap)
        if envmap.suffix.lower() not in (".exr", ".hdr", ".rgbe", ".pfm", ".png", ".jpg", ".jpeg"):
            raise SceneError(f"{envmap}: give the environment map as an EXR or HDR (RGBE) file")
        if not envmap.is_file():
            raise SceneError(f"{envmap}: no such environment map")
    register()
    tmp = tempfile.TemporaryDirectory(prefix="ndae_mesh_")
    try:
        scene = mi.load_dict(mesh_scene(mesh, first, res, spp, Path(tmp.name), envmap, uv_scale))
    except Exception as e:
        what = envmap if envmap is not None else path
        raise SceneError(f"{what}: Mitsuba cannot load it ({mitsuba_message(e, Path(what))})") from None
    return SceneSequence(scene, spp, keep=tmp)
