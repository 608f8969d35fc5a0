"""`ndae batch` on a local Ray instance: a batch completes and writes its summary, a rerun trains nothing, a bad
exemplar fails alone, and a worker killed mid-training is retried and ends bit-identical to an uninterrupted run."""

from __future__ import annotations

import json
import re
import sys

import jax
import numpy as np
import pytest
from conftest import growing_spots, run_on_one_core, tiny_rgb_config
from PIL import Image

from ndae.pipeline.batch import BatchError, check_task_fits, plan
from ndae.pipeline.cli import main

ray = pytest.importorskip("ray")


def tiny_config(path):
    """The shared tiny RGB config, checkpointing every 4 iterations (where the killed task resumes)."""
    path.write_text(json.dumps(tiny_rgb_config(checkpoint_every=4).to_dict()))
    return path


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A manifest of three exemplars: two identical ones (one will be killed once) and an unreadable one."""
    root = tmp_path_factory.mktemp("batch_src")
    imgs = [Image.fromarray(f) for f in growing_spots()]
    imgs[0].save(root / "spots.gif", save_all=True, append_images=imgs[1:], duration=50, loop=0)
    (root / "broken.gif").write_bytes(b"GIF89a, but nothing else")
    tiny_config(root / "tiny.json")
    manifest = {
        "defaults": {"kind": "rgb", "config": "tiny.json"},
        "exemplars": [
            {"name": "killed", "path": "spots.gif"},
            {"name": "straight", "path": "spots.gif"},
            {"name": "broken", "path": "broken.gif"},
        ],
    }
    (root / "batch.json").write_text(json.dumps(manifest))
    return root


def test_plan_reads_folders_and_manifests_and_refuses_what_it_cannot_tell(source, tmp_path):
    jobs = plan(source / "batch.json", {"kind": "auto"})
    assert [j.name for j in jobs] == ["killed", "straight", "broken"]
    assert all(j.kind == "rgb" and j.config().size == 16 for j in jobs)
    with pytest.raises(BatchError, match="cannot tell an RGB time-lapse from a flash-lit one"):
        plan(source, {"kind": "auto"})
    jobs = plan(source, {"kind": "svbrdf", "size": 32, "iters": 10})
    assert [j.name for j in jobs] == ["broken", "spots"] and jobs[1].config().iters == 10
    toml = tmp_path / "b.toml"
    toml.write_text('[defaults]\nkind = "rgb"\n[[exemplars]]\npath = "x.gif"\nseed = 3\n')
    (job,) = plan(toml, {})
    assert job.seed == 3 and job.exemplar == str((tmp_path / "x.gif").resolve())
    bad = {
        '{"exemplars": [{"path": "a.gif", "colour": 1}]}': "unknown option(s) colour",
        '{"exemplars": [{"path": "a.gif"}, {"path": "b/a.gif"}]}': "two exemplars named 'a'",
        '{"exemplars": [{"name": "x"}]}': 'exemplars[0] needs a "path"',
        '{"exemplars": [{"path": "a.gif", "kind": "rgb", "iters": 0}]}': "'iters' must be a positive integer",
        '{"exemplars": [{"path": "a.gif", "kind": "paint"}]}': "kind must be rgb or svbrdf",
        '{"exemplars": []}': 'under "exemplars"',
        "{not json": "unreadable manifest",
    }
    for text, expected in bad.items():
        (tmp_path / "m.json").write_text(text)
        with pytest.raises(BatchError, match=re.escape(expected)):
            plan(tmp_path / "m.json", {"kind": "rgb"})


def test_batch_retries_a_killed_worker_skips_finished_runs_and_isolates_bad_input(
    source, tmp_path, monkeypatch, capsys
):
    from ndae.ode.sample import load_run

    root = tmp_path / "out"
    monkeypatch.setenv("NDAE_BATCH_TEST_EXIT_AFTER", "killed:4")  # its first task exits after 4 iterations
    args = ["batch", str(source / "batch.json"), "--out", str(root), "--evaluate", "--max-retries", "2"]
    assert main(args) == 0
    assert not ray.is_initialized()  # the local instance is shut down
    summary = json.loads((root / "summary.json").read_text())
    rows = {r["name"]: r for r in summary["exemplars"]}
    assert summary["format"] == "ndae-batch" and summary["counts"] == {"done": 2, "skipped": 0, "failed": 1}
    assert rows["killed"]["status"] == "done" and rows["killed"]["attempts"] == 2
    assert rows["straight"]["attempts"] == 1 and rows["straight"]["iterations"] == 12
    assert rows["broken"]["status"] == "failed" and "broken.gif" in rows["broken"]["error"]
    for name in ("killed", "straight"):
        m = rows[name]["metrics"]
        assert 0 <= m["time_order"] <= 1 and m["gram"] > 0 and m["swd"] > 0
        assert (root / name / "sample" / "sample.json").is_file()
    assert set(summary["mean"]) >= {"gram", "swd", "non_straightness", "time_order", "structure", "colour_path"}
    # the killed run resumed from its checkpoint at 4 and ended where the uninterrupted one did, bit for bit
    a, b = (load_run(root / n / "run").model for n in ("killed", "straight"))
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    logs = {n: (root / n / "run" / "log.jsonl").read_text().splitlines() for n in ("killed", "straight")}
    assert [json.loads(l)["iter"] for l in logs["killed"]] == list(range(12))
    table = capsys.readouterr().out
    assert "mean" in table and "killed" in table and "failed" in table
    # again: the finished exemplars are skipped (no training, nothing rewritten), the broken one fails again
    stamp = (root / "killed" / "run" / "checkpoint.ndae").stat().st_mtime_ns
    assert main(args) == 0
    summary = json.loads((root / "summary.json").read_text())
    assert summary["counts"] == {"done": 0, "skipped": 2, "failed": 1}
    assert (root / "killed" / "run" / "checkpoint.ndae").stat().st_mtime_ns == stamp
    for n, lines in logs.items():
        assert (root / n / "run" / "log.jsonl").read_text().splitlines() == lines
    assert main([*args[:4], "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "killed  rgb  quick  16  12  0  done" in out and "broken" in out


def test_batch_refuses_a_foreign_root_and_names_the_missing_extra(source, tmp_path, monkeypatch, capsys):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("x")
    assert main(["batch", str(source / "batch.json"), "--out", str(tmp_path / "mine")]) == 2
    assert "holds no summary.json of an earlier batch" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    assert main(["batch", str(source / "batch.json"), "--out", str(tmp_path / "new")]) == 2
    assert "pip install 'ndae[cluster]'" in capsys.readouterr().err


class _Cluster:
    """What :func:`check_task_fits` asks of Ray: its nodes and their resources."""

    def __init__(self, *nodes):
        self._nodes = nodes

    def nodes(self):
        return [{"Alive": alive, "Resources": res} for alive, res in self._nodes]


def test_a_task_no_node_can_hold_is_refused_instead_of_waiting_forever(source, tmp_path, capsys):
    cluster = _Cluster((True, {"CPU": 8.0}), (True, {"CPU": 2.0, "GPU": 1.0}), (False, {"CPU": 64.0, "GPU": 8.0}))
    check_task_fits(cluster, 8, 0)
    check_task_fits(cluster, 2, 1)
    with pytest.raises(
        BatchError,
        match=r"--cpus-per-run 4 --gpus-per-run 1: no Ray node has that many \(at most 8 "
        r"CPUs and 1 GPUs on one node\)",
    ):
        check_task_fits(cluster, 4, 1)  # 8 CPUs on one node, a GPU on another; the dead node counts for nothing
    # on the local instance: a clear error, not a progress bar that waits for ever
    root = tmp_path / "out"
    assert main(["batch", str(source / "batch.json"), "--out", str(root), "--cpus-per-run", "1000"]) == 2
    assert "--cpus-per-run 1000 --gpus-per-run 0: no Ray node has that many" in capsys.readouterr().err
    assert not ray.is_initialized() and not (root / "summary.json").exists()


def test_the_local_instance_counts_the_cpus_this_process_may_use():
    """Under an affinity of one CPU (taskset, a SLURM slot) a local Ray instance has one CPU, not the machine's."""
    code = (
        "from ndae.pipeline.batch import start_ray\n"
        "ray = start_ray('local')\n"
        "print(ray.cluster_resources()['CPU'])\n"
        "ray.shutdown()"
    )
    assert run_on_one_core(code).stdout.split()[-1] == "1.0"
