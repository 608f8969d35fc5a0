"""``ndae view``: the browser viewer of a run or an export folder (viewer/), optionally served on 127.0.0.1."""

from __future__ import annotations

from pathlib import Path

from .commands import sample_setup


def cmd_view(a) -> dict:
    """Write the viewer folder: from an export folder its maps; from an svBRDF run the same maps as `ndae export`
    with the same --size / --frames / --seed (kept in DIR/export/, EXR + 8-bit PNG maps); from an RGB run a frame
    player of the same frames as `ndae sample`. With --serve, serve it until Ctrl-C."""
    from ndae.export.exr import MANIFEST, ExportError, read_manifest
    from ndae.export.outdir import OutputFolder
    from ndae.viewer.build import MANIFEST as VIEW_MANIFEST
    from ndae.viewer.build import build_rgb, build_svbrdf, read_view
    from ndae.viewer.serve import serve

    source = Path(a.source)
    if not source.is_dir():
        raise ExportError(f"{source}: not a folder; give a run folder (ndae train) or an export folder (ndae export)")
    if (source / VIEW_MANIFEST).is_file() and a.out is None:  # a viewer folder already: serve it as it is
        view = read_view(source)
        if a.serve:
            serve(source, a.port)
        else:
            print(f"ndae view: {source} is a viewer folder already; serve it with `ndae view {source} --serve`")
        return {"out": str(source), "kind": view["kind"], "frames": len(view["frames"]), "size": view["size"]}
    is_export = (source / MANIFEST).is_file()
    if not is_export and not (source / "config.json").is_file():
        raise ExportError(f"{source}: neither an ndae export folder (no {MANIFEST}) nor a run folder (no config.json)")
    root = Path(a.out) if a.out else source.parent / f"{source.name}_view"
    if is_export:
        manifest = read_manifest(source)  # a damaged export fails here, before anything is written
        if a.size and a.size != manifest["size"]:
            raise ValueError(
                f"--size {a.size}: {source} holds {manifest['size']}x{manifest['size']} maps; export the run at "
                f"that size (ndae export --size), or view the run itself"
            )
        out = OutputFolder.open(root, "view", overwrite=a.overwrite)
        with out:
            view = build_svbrdf(source, manifest, out, title=source.name, frames=a.frames)
    else:
        from ndae.ode.sample import sample

        from .svbrdf import write_maps

        out = OutputFolder.open(root, "view", overwrite=a.overwrite)
        loaded, size, times = sample_setup(source, a.size, a.frames)
        title = f"{source.name} (iteration {loaded.iteration}, seed {a.seed})"
        with out:
            sampled = sample(loaded, size, times, seed=a.seed)
            maps = sampled.maps()
            if maps is not None:
                manifest = write_maps(loaded, maps, times, a.seed, out, "export", png=8)
                view = build_svbrdf(out.root / "export", manifest, out, title=title)
            else:
                view = build_rgb(sampled.images(), loaded.exemplar_times(times), out, title=title)
    n, size = len(view["frames"]), view["size"]
    print(f"ndae view: {view['kind']} viewer of {n} frames at {size}x{size} -> {out.root}/index.html")
    if a.serve:
        serve(out.root, a.port)
    else:
        print(f"  open it with `ndae view {out.root} --serve` (or put the folder on any static web server)")
    return {"out": str(out.root), "kind": view["kind"], "frames": n, "size": size}
