"""The error surface as a contract, and the guarantees about a user's files: every bad input stops with exit code 2
and one line naming the file or option, leaving every file that was there untouched; output folders never lose a
user's files; one trainer per run; a killed run resumes to the same parameters; the readers survive fuzzing."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from ndae.pipeline.cli import main

sys.path.insert(0, str(Path(__file__).parent))
import fuzzing  # noqa: E402


def tree(root: Path) -> dict[str, str]:
    """Every file under ``root`` and its SHA-256 (folders as '<dir>')."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "<dir>" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def run_cli(args: list[str], capsys) -> tuple[int, list[str]]:
    try:
        code = main([str(a) for a in args])
    except SystemExit as e:  # argparse's usage errors
        code = e.code
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    return code, err


def _frames_folder(tmp: Path, n=3, sizes=None, stamps=None) -> Path:
    d = tmp / "frames"
    d.mkdir()
    for i in range(n):
        w, h = sizes[i] if sizes else (16, 16)
        Image.new("RGB", (w, h), (40 * i, 90, 120)).save(d / f"f{i}.png")
    if stamps is not None:
        (d / "timestamps.txt").write_text(stamps)
    return d


def _run_copy(tmp: Path, run: Path, edit=None) -> Path:
    dst = tmp / "run"
    shutil.copytree(run, dst)
    if edit:
        edit(dst)
    return dst


def _config_edit(**changes):
    def edit(run: Path):
        p = run / "config.json"
        text = p.read_text()
        cfg = json.loads(text)
        for k, v in changes.items():
            if v is KeyError:
                cfg.pop(k)
            else:
                cfg[k] = v
        p.write_text(json.dumps(cfg))  # NaN is written by Python as the non-JSON token NaN

    return edit


def _fake_export(tmp: Path, **manifest) -> Path:
    d = tmp / "export"
    m = fuzzing.real_export(d)
    for k, v in manifest.items():
        if v is KeyError:
            m.pop(k)
        else:
            m[k] = v
    (d / "manifest.json").write_text(json.dumps(m))
    return d


def _damaged_export(tmp: Path) -> Path:
    d = _fake_export(tmp)
    (d / "frame_0000.exr").write_bytes(np.random.default_rng(0).bytes(300))
    return d


# Each case builds its input in tmp and returns (argv, a piece the one-line message must contain).
CASES = {
    "train: missing exemplar": lambda t, r, g: (
        ["train", t / "nope.webp", "--out", t / "o"],
        "nope.webp: no such file",
    ),
    "train: truncated GIF": lambda t, r, g: (
        (t / "bad.gif").write_bytes(g.read_bytes()[:60]) and ["train", t / "bad.gif", "--out", t / "o"],
        "bad.gif",
    ),
    "train: one frame": lambda t, r, g: (
        Image.new("RGB", (16, 16)).save(t / "one.png") or ["train", t / "one.png", "--out", t / "o"],
        "at least 2",
    ),
    "train: folder without frames": lambda t, r, g: (
        (t / "e").mkdir() or (t / "e" / "a.txt").write_text("x") and ["train", t / "e", "--out", t / "o"],
        "no PNG/JPG/EXR frames",
    ),
    "train: mixed frame sizes": lambda t, r, g: (
        ["train", _frames_folder(t, sizes=[(16, 16), (16, 16), (8, 16)]), "--out", t / "o"],
        "differs from the first frame",
    ),
    "train: NaN timestamp": lambda t, r, g: (
        ["train", _frames_folder(t, stamps="0\nnan\n2"), "--out", t / "o"],
        "must be finite numbers (found nan)",
    ),
    "train: infinite timestamp": lambda t, r, g: (
        ["train", _frames_folder(t, stamps="0\n1\ninf"), "--out", t / "o"],
        "must be finite numbers (found inf)",
    ),
    "train: decreasing timestamps": lambda t, r, g: (
        ["train", _frames_folder(t, stamps="0\n2\n1"), "--out", t / "o"],
        "increase strictly",
    ),
    "train: text timestamps": lambda t, r, g: (
        ["train", _frames_folder(t, stamps="0\none\n2"), "--out", t / "o"],
        "one number per line",
    ),
    "train: --out is a file": lambda t, r, g: (
        (t / "f.txt").write_text("mine") and ["train", g, "--out", t / "f.txt"],
        "is a file",
    ),
    "train: --out holds other files": lambda t, r, g: (
        (t / "o").mkdir() or (t / "o" / "notes.txt").write_text("mine") and ["train", g, "--out", t / "o"],
        "holds no ndae run",
    ),
    "train: negative seed": lambda t, r, g: (["train", g, "--out", t / "o", "--seed", "-1"], "--seed"),
    "train: size beyond memory": lambda t, r, g: (
        ["train", g, "--out", t / "o", "--size", "100000"],
        "the largest size that fits is",
    ),
    "train: resume another kind": lambda t, r, g: (
        ["train", g, "--out", _run_copy(t, r), "--resume", "--kind", "svbrdf"],
        "of kind 'rgb'",
    ),
    "train: resume with a moved exemplar": lambda t, r, g: (
        ["train", g, "--resume", "--out", _run_copy(t, r, _config_edit(exemplar=str(t / "gone.gif")))],
        "path from",
    ),
    "sample: not a run": lambda t, r, g: (
        (t / "e").mkdir() or ["sample", t / "e", "--out", t / "s"],
        "not a run folder",
    ),
    "sample: truncated checkpoint": lambda t, r, g: (
        [
            "sample",
            _run_copy(t, r, lambda d: (d / "checkpoint.ndae").write_bytes((d / "checkpoint.ndae").read_bytes()[:100])),
            "--out",
            t / "s",
        ],
        "corrupt or incompatible checkpoint",
    ),
    "sample: config not JSON": lambda t, r, g: (
        ["sample", _run_copy(t, r, lambda d: (d / "config.json").write_text("{")), "--out", t / "s"],
        "not valid JSON",
    ),
    "sample: config size of the wrong type": lambda t, r, g: (
        ["sample", _run_copy(t, r, _config_edit(size="sixteen")), "--out", t / "s"],
        "field 'size' must be an integer",
    ),
    "sample: empty config": lambda t, r, g: (
        ["sample", _run_copy(t, r, lambda d: (d / "config.json").write_text("{}")), "--out", t / "s"],
        "missing field 'kind'",
    ),
    "sample: NaN in config": lambda t, r, g: (
        ["sample", _run_copy(t, r, _config_edit(lr=float("nan"))), "--out", t / "s"],
        "non-finite number NaN",
    ),
    "sample: config with an unknown warm-up": lambda t, r, g: (
        ["sample", _run_copy(t, r, _config_edit(warmup="fast")), "--out", t / "s"],
        "field 'warmup' must be one of solve, euler, direct, seeded, got 'fast'",
    ),
    "sample: config with a bad phase": lambda t, r, g: (
        ["sample", _run_copy(t, r, _config_edit(phases=[{"loss": "global"}])), "--out", t / "s"],
        "missing field 'phases[0].iters'",
    ),
    "sample: --out is a file": lambda t, r, g: (
        (t / "f.txt").write_text("mine") and ["sample", r, "--out", t / "f.txt"],
        "is a file",
    ),
    "sample: --out holds other files": lambda t, r, g: (
        (t / "s").mkdir() or (t / "s" / "mine.png").write_bytes(b"x") and ["sample", r, "--out", t / "s"],
        "--overwrite",
    ),
    "sample: --out inside a read-only place": lambda t, r, g: (
        ["sample", r, "--out", "/proc/ndae-test/s"],
        "cannot write",
    ),
    "sample: negative seed": lambda t, r, g: (["sample", r, "--out", t / "s", "--seed", "-1"], "--seed"),
    "sample: zero fps": lambda t, r, g: (["sample", r, "--out", t / "s", "--fps", "0"], "--fps"),
    "sample: frames beyond memory": lambda t, r, g: (
        ["sample", r, "--out", t / "s", "--frames", "100000000"],
        "needs about",
    ),
    "relight: a light that is not finite": lambda t, r, g: (
        ["relight", r, "--out", t / "x", "--light", "nan,0"],
        "finite numbers",
    ),
    "export: an RGB run": lambda t, r, g: (["export", r, "--out", t / "x"], "needs an svBRDF run"),
    "relight: an RGB run": lambda t, r, g: (["relight", r, "--out", t / "x"], "needs an svBRDF run"),
    "render: neither run nor export": lambda t, r, g: (
        (t / "e").mkdir() or ["render", t / "e", "--out", t / "v.mp4"],
        "neither an ndae export folder",
    ),
    "render: manifest without version": lambda t, r, g: (
        ["render", _fake_export(t, format_version=KeyError), "--out", t / "v.mp4"],
        "no valid 'format_version'",
    ),
    "render: newer manifest": lambda t, r, g: (
        ["render", _fake_export(t, format_version=99), "--out", t / "v.mp4"],
        "newer than this ndae reads",
    ),
    "render: manifest with no frames": lambda t, r, g: (
        ["render", _fake_export(t, frames=[]), "--out", t / "v.mp4"],
        "'frames' must be a non-empty list",
    ),
    "render: random bytes as EXR": lambda t, r, g: (
        ["render", _damaged_export(t), "--out", t / "v.mp4", "--scene", "flash", "--variant", "scalar_rgb"],
        "unreadable or truncated EXR",
    ),
    "render: output group taken by a user's file": lambda t, r, g: (
        (t / "v.gif").write_bytes(b"mine") and ["render", _fake_export(t), "--out", t / "v.mp4"],
        "already holds v.gif",
    ),
    "evaluate: --out is a user's file": lambda t, r, g: (
        (t / "m.json").write_text("{}") and ["evaluate", r, "--exemplar", g, "--out", t / "m.json"],
        "not written by ndae",
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_one_line_and_touches_nothing(name, trained_run, tmp_path, capsys):
    run, gif = trained_run
    args, expect = CASES[name](tmp_path, run, gif)
    before, run_before = tree(tmp_path), tree(run)
    code, err = run_cli(args, capsys)
    assert code == 2, (name, err)
    assert len(err) == 1, (name, err)
    assert err[0].startswith("ndae"), err
    assert "Traceback" not in err[0] and expect in err[0], (name, err[0])
    assert tree(tmp_path) == before and tree(run) == run_before, f"{name}: files changed"


# -- output folders ---------------------------------------------------------------------------------------------------


def test_sample_again_replaces_only_its_own_files(trained_run, tmp_path, capsys):
    run, _ = trained_run
    out = tmp_path / "s"
    assert main(["sample", str(run), "--out", str(out), "--frames", "6"]) == 0
    marker = json.loads((out / "ndae-output.json").read_text())
    assert marker["format"] == "ndae-output" and "frames/frame_0005.png" in marker["written"]
    (out / "frames" / "frame_9999.png").write_bytes(b"the user's")
    (out / "notes.txt").write_text("the user's")
    assert main(["sample", str(run), "--out", str(out), "--frames", "3"]) == 0
    assert sorted(p.name for p in (out / "frames").glob("frame_0*.png")) == [f"frame_{i:04d}.png" for i in range(3)]
    assert (out / "frames" / "frame_9999.png").read_bytes() == b"the user's"
    assert (out / "notes.txt").read_text() == "the user's"
    # a user's file at a name the new sample would write is refused, not overwritten
    (out / "frames" / "frame_0004.png").write_bytes(b"the user's too")
    code, err = run_cli(["sample", run, "--out", out, "--frames", "6"], capsys)
    assert code == 2 and len(err) == 1 and "frame_0004.png: exists and was not written by ndae" in err[0]
    assert (out / "frames" / "frame_0004.png").read_bytes() == b"the user's too"


def test_overwrite_writes_beside_a_users_files(trained_run, tmp_path):
    run, _ = trained_run
    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    (out / "sample.json").write_text("the user's")
    assert main(["sample", str(run), "--out", str(out), "--frames", "3", "--overwrite"]) == 0
    assert (out / "keep.txt").read_text() == "x"
    assert json.loads((out / "sample.json").read_text())["format"] == "ndae-sample"


def test_a_hostile_marker_cannot_delete_outside(trained_run, tmp_path):
    run, _ = trained_run
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "s"
    out.mkdir()
    (out / "ndae-output.json").write_text(
        json.dumps(
            {
                "format": "ndae-output",
                "written": ["../victim.txt", str(victim), "a/../../victim.txt", "frames/frame_0000.png"],
            }
        )
    )
    assert main(["sample", str(run), "--out", str(out), "--frames", "2"]) == 0
    assert victim.read_text() == "precious"


def test_export_keeps_a_users_exr_and_replaces_its_own(svbrdf_run, tmp_path):
    run = svbrdf_run
    out = tmp_path / "x"
    assert main(["export", str(run), "--out", str(out), "--frames", "4", "--size", "16"]) == 0
    (out / "frame_final.exr").write_bytes(b"the user's")
    assert main(["export", str(run), "--out", str(out), "--frames", "2", "--size", "16"]) == 0
    assert sorted(p.name for p in out.glob("frame_*.exr")) == ["frame_0000.exr", "frame_0001.exr", "frame_final.exr"]
    assert (out / "frame_final.exr").read_bytes() == b"the user's"
    assert len(json.loads((out / "manifest.json").read_text())["frames"]) == 2


def test_failed_command_on_a_new_folder_leaves_nothing(tmp_path, capsys):
    (tmp_path / "e").mkdir()
    code, _ = run_cli(["sample", tmp_path / "e", "--out", tmp_path / "new" / "s"], capsys)
    assert code == 2 and not (tmp_path / "new").exists()


# -- run folders: lock, temporaries, log ------------------------------------------------------------------------------


def test_second_trainer_on_a_run_is_refused_and_a_stale_lock_taken_over(trained_run, tmp_path, capsys):
    from ndae.ode.checkpoint import RunLock

    run, gif = trained_run
    copy = _run_copy(tmp_path, run)
    with RunLock(copy):
        code, err = run_cli(["train", gif, "--out", copy, "--resume"], capsys)
        assert code == 2 and len(err) == 1 and f"PID {os.getpid()}" in err[0] and "another trainer" in err[0]
    assert not (copy / "train.lock").exists()
    # a lock file left by a killed trainer (no process holds it): taken over with a message
    (copy / "train.lock").write_text(json.dumps({"pid": 999999, "host": "elsewhere"}))
    (copy / "checkpoint.ndae.4242.tmp").write_bytes(b"")  # and a temporary a crash left behind
    (copy / "checkpoint.ndae.tmp").write_bytes(b"")
    assert main(["train", str(gif), "--out", str(copy), "--resume", "--iters", "13"]) == 0
    err = capsys.readouterr().err
    assert "taking over the stale lock" in err and "PID 999999 on elsewhere" in err
    assert not list(copy.glob("*.tmp")) and not (copy / "train.lock").exists()


def test_a_new_run_starts_in_a_folder_left_by_a_start_killed_early(spots_gif, tiny_config, tmp_path):
    from ndae.ode.train import train

    out = tmp_path / "r"
    out.mkdir()
    (out / "train.lock").write_text(json.dumps({"pid": 999999, "host": "here"}))
    (out / "config.json.4242.tmp").write_bytes(b"{")
    res = train(spots_gif, out, tiny_config.with_iters(2), progress=False)
    assert res["iters_done"] == 2 and json.loads((out / "config.json").read_text())["kind"] == "rgb"
    assert sorted(p.name for p in out.iterdir() if p.is_file()) == ["checkpoint.ndae", "config.json", "log.jsonl"]


def test_resume_appends_to_the_log_without_rewriting_it(trained_run, tmp_path):
    from ndae.ode.checkpoint import truncate_log

    log = tmp_path / "log.jsonl"
    log.write_text("".join(json.dumps({"iter": i}) + "\n" for i in range(5)))
    inode = log.stat().st_ino
    truncate_log(log, 5)  # nothing past the checkpoint: left as it is
    assert log.stat().st_ino == inode
    with open(log, "a") as f:
        f.write('{"iter": 5}\n{"iter": 6, "lo')  # lines past the checkpoint, the last one cut by a crash
    truncate_log(log, 5)
    assert [json.loads(line)["iter"] for line in log.read_text().splitlines()] == [0, 1, 2, 3, 4]


KILL_SCRIPT = r"""
import dataclasses, sys
from ndae.ode.config import PhaseConfig, preset
from ndae.ode.train import train
from ndae.ode.unet import UNetConfig
cfg = dataclasses.replace(preset("rgb", "quick"), teacher_phases=(), size=16, frames=12,
                          unet=UNetConfig(channels=4, widths=(8, 16), attention=False),
                          phases=(PhaseConfig("global", 40, 3),), eval_every=20, checkpoint_every=3,
                          features="random", lr=5e-3, distance="gram")
train(sys.argv[1], sys.argv[2], cfg, resume=sys.argv[3] == "1", progress=False)
"""


def test_kill_9_at_random_points_then_resume_gives_the_same_parameters(spots_gif, tmp_path):
    """SIGKILL a trainer twice at random moments (the checkpoint is written every 3 iterations, so kills land in or
    near a write), then leave what a kill in the middle of a checkpoint write leaves; resume each time. The end state
    equals an uninterrupted run's, bit for bit, and the log holds every iteration once."""
    env = {
        **os.environ,
        "NDAE_OFFLINE": "1",
        "JAX_PLATFORMS": "cpu",
    }  # later processes load the compiled code from the session's XLA cache (conftest): the script trains on the
    # Gram loss, whose step XLA can cache (the SWD's calls back into NumPy to sort, and XLA never caches a callback)
    cmd = lambda out, resume: [sys.executable, "-c", KILL_SCRIPT, str(spots_gif), str(out), resume]
    subprocess.run(cmd(tmp_path / "whole", "0"), check=True, env=env, capture_output=True)
    rng = np.random.default_rng(0)
    out, kills = tmp_path / "killed", 0
    for _ in range(2):
        p = subprocess.Popen(
            cmd(out, "1" if (out / "config.json").exists() else "0"),
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.time() + 60
        start = _logged(out)
        while time.time() < deadline and p.poll() is None and _logged(out) < start + 2:
            time.sleep(0.05)
        time.sleep(rng.uniform(0.0, 0.4))
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
            kills += 1
        p.wait()
    assert kills == 2
    # and what a kill in the middle of a checkpoint write leaves: half a temporary, the log's last line cut
    (out / "checkpoint.ndae.31337.tmp").write_bytes((out / "checkpoint.ndae").read_bytes()[:1000])
    with open(out / "log.jsonl", "a") as f:
        f.write('{"iter": 39, "lo')
    subprocess.run(cmd(out, "1"), check=True, env=env, capture_output=True)
    assert not list(out.glob("*.tmp"))
    from ndae.ode.sample import load_run

    a, b = load_run(tmp_path / "whole"), load_run(out)
    assert a.iteration == b.iteration == 40
    import equinox as eqx
    import jax

    la, lb = (jax.tree_util.tree_leaves(eqx.filter(m.model, eqx.is_array)) for m in (a, b))
    assert all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))
    iters = [json.loads(line)["iter"] for line in (out / "log.jsonl").read_text().splitlines()]
    assert iters == list(range(40)), "log lines lost or repeated"


def test_framewise_baseline_killed_then_resumed_equals_an_uninterrupted_one(spots_gif, tmp_path, capsys):
    """SIGKILL a frame-wise baseline after its first frames; `--resume` goes on from the frames it finished and
    writes what an uninterrupted baseline writes, then drops its resume data. Resuming where there is nothing to
    resume, or with other settings, is refused with one line naming the file."""
    args = lambda out: ["baseline", "framewise", str(spots_gif), "--out", str(out), "--size", "16", "--frames", "8"]
    settings = ["--iters", "60", "--features", "random"]
    code = "import sys; from ndae.pipeline.cli import main; sys.exit(main(sys.argv[1:]))"
    killed = tmp_path / "killed"
    p = subprocess.Popen(
        [sys.executable, "-c", code, *args(killed), *settings],
        env={**os.environ, "NDAE_OFFLINE": "1"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while time.time() < deadline and p.poll() is None and not (killed / "progress" / "frame_0000.npz").exists():
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    left = sorted((killed / "progress").glob("frame_*.npz"))
    assert 1 <= len(left) < 8 and not (killed / "config.json").exists()
    shutil.copytree(killed, tmp_path / "other")
    assert main([*args(killed), *settings, "--resume"]) == 0
    whole = tmp_path / "whole"
    assert main([*args(whole), *settings]) == 0
    for a in sorted((whole / "frames").glob("*.png")):
        assert (killed / "frames" / a.name).read_bytes() == a.read_bytes(), a.name
    done, ref = (json.loads((f / "config.json").read_text()) for f in (killed, whole))
    assert done["final_losses"] == ref["final_losses"] and len(done["final_losses"]) == 8
    assert not (killed / "progress").exists()
    assert not [f for f in json.loads((killed / "ndae-output.json").read_text())["written"] if "progress" in f]
    capsys.readouterr()
    assert main([*args(tmp_path / "new"), *settings, "--resume"]) == 2
    assert "progress/settings.json: no interrupted baseline to resume here" in capsys.readouterr().err
    assert main([*args(tmp_path / "other"), "--iters", "61", "--features", "random", "--resume"]) == 2
    assert "settings.json: the baseline there was started with other settings" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()  # a refused resume writes nothing


def _logged(run: Path) -> int:
    try:
        return len((run / "log.jsonl").read_text().splitlines())
    except OSError:
        return 0


# -- smaller guarantees -----------------------------------------------------------------------------------------------


def test_video_encoding_does_not_fork_a_multithreaded_process(tmp_path):
    import jax.numpy as jnp

    from ndae.export.media import read_video_frames, write_mp4

    jnp.ones(3).block_until_ready()  # JAX's threads are running
    frames = np.linspace(0, 1, 4 * 8 * 8 * 3, dtype=np.float32).reshape(4, 8, 8, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # JAX's "os.fork() was called" is a RuntimeWarning
        write_mp4(frames, tmp_path / "v.mp4")
        assert read_video_frames(tmp_path / "v.mp4").shape == (4, 8, 8, 3)


def test_the_exr_librarys_own_messages_do_not_leak(tmp_path, capfd):
    from ndae.export.exr import ExportError, read_frame, write_frame

    write_frame(tmp_path / "a.exr", fuzzing.tiny_maps())
    (tmp_path / "b.exr").write_bytes((tmp_path / "a.exr").read_bytes()[:700])
    with pytest.raises(ExportError, match="b.exr: unreadable or truncated EXR"):
        read_frame(tmp_path / "b.exr")
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_memory_guard_names_the_estimate_and_the_largest_size():
    from ndae.ode.config import preset
    from ndae.ode.memory import MemoryGuardError, check_fits, train_bytes

    cfg = preset("rgb", "quick")
    assert 1.26e9 < train_bytes(cfg) < 3e9  # measured peak at 32^2: 1.26 GB (benchmarks/memory.py)
    check_fits(train_bytes(cfg), "x", available=int(8e9))
    with pytest.raises(
        MemoryGuardError,
        match=r"needs about .* GiB .* has 7.5 GiB available; the largest size that "
        r"fits is (\d+)",
    ) as e:
        check_fits(
            train_bytes(cfg, 4096),
            "training at 4096x4096",
            lambda s: train_bytes(cfg, s),
            4,
            available=int(7.5 * 2**30),
        )
    largest = int(str(e.value).rsplit(" ", 1)[-1])
    assert largest % 4 == 0 and train_bytes(cfg, largest) <= 7.5 * 2**30 < train_bytes(cfg, largest + 4)


@pytest.mark.parametrize("target", list(fuzzing.TARGETS))
def test_readers_survive_fuzzing(target, tmp_path):
    """A small budget here; ``python benchmarks/fuzz.py`` runs the same targets with a large one."""
    fx = fuzzing.make_fixtures(tmp_path)
    result = fuzzing.run_target(target, fx, examples=60)
    assert result["cases"] >= 50
