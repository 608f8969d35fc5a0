"""ndae installs under one namespace: `import ndae.renderer` works, and unrelated top-level packages named like
ndae's folders (export, pipeline, ...) neither shadow ndae nor are shadowed by it."""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys

FOLDERS = ("renderer", "ode", "export", "scenes", "metrics", "pipeline", "viewer")


def test_only_the_ndae_namespace_is_installed():
    assert importlib.metadata.distribution("ndae").read_text("top_level.txt").split() == ["ndae"]


def test_unrelated_top_level_packages_with_the_same_names_do_not_break_ndae(tmp_path):
    others = tmp_path / "site"
    for name in FOLDERS:  # another distribution's packages, first on the path
        (others / name).mkdir(parents=True)
        (others / name / "__init__.py").write_text(f"WHO = 'not ndae: {name}'\n")
    script = (
        "import sys, export, pipeline, renderer\n"
        "assert export.WHO == 'not ndae: export' and pipeline.WHO == 'not ndae: pipeline'\n"
        "import ndae.renderer, ndae.export.exr, ndae.pipeline.cli\n"
        "assert ndae.renderer.HALF_EXTENT > 0 and not hasattr(renderer, 'HALF_EXTENT')\n"
        "sys.exit(ndae.pipeline.cli.main(['synth', '--list']))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(others)}
    r = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "rust" in r.stdout and "patina" in r.stdout
    cli = subprocess.run(
        [os.path.join(os.path.dirname(sys.executable), "ndae"), "--help"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert cli.returncode == 0 and "synthesise" in cli.stdout, cli.stderr[-2000:]
