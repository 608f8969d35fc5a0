"""Run folders and checkpoints. Our files are data (JSON + arrays), never pickles.

A checkpoint is one file: a magic line, a JSON header (iteration, learning-rate schedule state, ...), then the
array leaves of (model, optimiser state, online ODE state) written by ``equinox.tree_serialise_leaves``. It is
written to a temporary file and renamed, so a crash never leaves a half-written checkpoint behind.
"""

from __future__ import annotations

import io
import json
import math
import os
import struct
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import equinox as eqx

MAGIC = b"NDAE-CKPT-1\n"
CONFIG = "config.json"
CHECKPOINT = "checkpoint.ndae"
LOG = "log.jsonl"


class RunError(ValueError):
    """A run folder or checkpoint that cannot be used; the message is one line naming the file."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write through a temporary file unique to this process (``NAME.PID.tmp``), then rename over ``path``."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def remove_stale_temporaries(run: Path, stems: Iterable[str] = ("checkpoint", "config", "log")) -> None:
    """Remove the temporary files a crashed writer left in a run folder (``*.tmp`` of :func:`atomic_write_bytes`
    for the files named ``STEM.*``, each stem one of ``stems``: ours only, never other files). Call it while
    holding the run's lock, so no live writer's file is removed."""
    stems = set(stems)
    for p in Path(run).glob("*.tmp"):
        if p.is_file() and p.name.split(".")[0] in stems:
            p.unlink()


class RunLock:
    """An exclusive lock on a run folder for training: ``train.lock`` holds the PID and host, and an ``flock`` on it
    lasts as long as the process, so the lock of a killed trainer is free again at once (its file is then taken
    over, with a message). A second trainer on the same folder stops with a one-line :class:`RunError`."""

    NAME = "train.lock"

    def __init__(self, run: Path):
        self.path = Path(run) / self.NAME
        self.fd: int | None = None

    def __enter__(self) -> RunLock:
        import fcntl
        import socket
        import sys

        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = _read_holder(fd)
                os.close(fd)
                raise RunError(
                    f"{self.path.parent}: another trainer is using this run ({holder}); wait for it or stop it"
                ) from None
            try:  # the file we locked may have been removed by a trainer that just finished: lock the new one
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        old = _read_holder(fd)
        if old:
            print(f"ndae: taking over the stale lock of a trainer that is gone ({old})", file=sys.stderr)
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname()}).encode(), 0)
        self.fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
            os.close(self.fd)  # closing releases the flock
            self.fd = None


def _read_holder(fd: int) -> str:
    try:
        h = json.loads(os.pread(fd, 4096, 0) or b"null")
        return f"PID {h['pid']} on {h['host']}"
    except (OSError, ValueError, TypeError, KeyError):
        return ""


def save_checkpoint(path: Path, header: dict[str, Any], tree: Any) -> None:
    buf = io.BytesIO()
    head = json.dumps(header).encode()
    buf.write(MAGIC)
    buf.write(struct.pack("<Q", len(head)))
    buf.write(head)
    eqx.tree_serialise_leaves(buf, tree)
    atomic_write_bytes(path, buf.getvalue())


def _split(data: bytes) -> tuple[dict[str, Any], bytes]:
    if not data.startswith(MAGIC):
        raise ValueError("not an ndae checkpoint (bad magic)")
    (n,) = struct.unpack("<Q", data[len(MAGIC) : len(MAGIC) + 8])
    start = len(MAGIC) + 8
    return json.loads(data[start : start + n]), data[start + n :]


def checkpoint_iteration(path: Path) -> int | None:
    """The iteration a checkpoint was written at, or None where there is no readable one."""
    try:
        return int(_split(Path(path).read_bytes())[0]["iter"])
    except (OSError, ValueError, KeyError, struct.error):
        return None


def load_checkpoint(path: Path, like: Any) -> tuple[dict[str, Any], Any]:
    """Read a checkpoint into the structure of ``like``; any damage is a one-line :class:`RunError`."""
    if not path.is_file():
        raise RunError(f"{path}: no checkpoint")
    try:
        header, rest = _split(path.read_bytes())
        _check_header(header)
        with warnings.catch_warnings():  # numpy's notes on a damaged array header: the error below says it all
            warnings.simplefilter("ignore")
            tree = eqx.tree_deserialise_leaves(io.BytesIO(rest), like)
    except Exception as e:
        msg = str(e).splitlines()[0][:120] if str(e) else e.__class__.__name__
        raise RunError(f"{path.name} in {path.parent}: corrupt or incompatible checkpoint ({msg})") from None
    return header, tree


def _check_header(h: Any) -> None:
    num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
    if not isinstance(h, dict):
        raise ValueError("header is not an object")
    if not (isinstance(h.get("iter"), int) and not isinstance(h["iter"], bool) and h["iter"] >= 0):
        raise ValueError(f"bad iteration {h.get('iter')!r}")
    for key in ("lr", "plateau_best", "plateau_iter", "t0"):
        if not num(h.get(key)) or (key != "plateau_best" and not math.isfinite(h[key])):
            raise ValueError(f"bad header field {key}={h.get(key)!r}")


def read_config(run: Path) -> dict[str, Any]:
    p = Path(run) / CONFIG
    if not p.is_file():
        raise RunError(f"{run}: not a run folder (no {CONFIG})")
    try:
        data = loads_strict(p.read_text())
    except UnicodeDecodeError:
        raise RunError(f"{p}: not valid JSON (not UTF-8 text)") from None
    except json.JSONDecodeError as e:
        raise RunError(f"{p}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except ValueError as e:
        raise RunError(f"{p}: {e}") from None
    if not isinstance(data, dict):
        found = {list: "an array", str: "a string", bool: "true/false", type(None): "null"}.get(type(data), "a number")
        raise RunError(f"{p}: not an ndae run config (a JSON object is expected, found {found})")
    return data


def load_config(run: Path):
    """A run's :class:`ode.config.TrainConfig`, read, type-checked and checked for sizes the network can use; any
    problem is a one-line :class:`RunError` naming the file and the field."""
    from .config import TrainConfig

    meta = read_config(run)
    try:
        cfg = TrainConfig.from_dict(meta)
        cfg.check()
    except ValueError as e:
        raise RunError(f"{Path(run) / CONFIG}: not an ndae run config ({e})") from None
    return cfg, meta


# what a run is, as opposed to how long it trains: resuming as another of these would mix two models in one run
# (each with the value of the runs written before the field existed)
IDENTITY = {"order": 1, "keyframes": 0, "until": 1.0}
_OPTION = {"order": "--order", "keyframes": "--keyframes", "until": "--until"}


def check_resumable(run: Path, cfg) -> dict[str, Any]:
    """The run's config, or a one-line error when the run folder holds another kind of run, another model order or
    other training frames than ``cfg`` asks for."""
    saved = read_config(run)
    if saved.get("kind") != cfg.kind:
        raise RunError(f"{Path(run) / CONFIG}: this run is of kind '{saved.get('kind')}', not '{cfg.kind}'")
    for name, default in IDENTITY.items():
        have, want = saved.get(name, default), getattr(cfg, name)
        if have != want:
            raise RunError(
                f"{Path(run) / CONFIG}: this run has {name} {have}, not {want}; resume it with {_OPTION[name]} {have}"
            )
    return saved


def loads_strict(text: str) -> Any:
    """JSON as the standard defines it: NaN and Infinity (which Python's reader accepts) are refused."""

    def refuse(name: str):
        raise ValueError(f"non-finite number {name} (not valid JSON)")

    return json.loads(text, parse_constant=refuse)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_json(path: Path, obj: Any) -> None:
    """Valid JSON, atomically: a NaN or infinite number (an undefined metric) is written as null."""
    atomic_write_bytes(Path(path), (json.dumps(_finite(obj), indent=2, allow_nan=False) + "\n").encode())


def truncate_log(path: Path, upto_iter: int) -> None:
    """Drop log lines of iterations at or past ``upto_iter`` (those after the checkpoint a run resumes from), and
    unreadable ones (a line cut by a crash). The file is rewritten, atomically, only when there is something to
    drop; otherwise training appends to it as it is."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines()
    keep = []
    for line in lines:
        try:
            if json.loads(line).get("iter", -1) < upto_iter:
                keep.append(line)
        except (json.JSONDecodeError, AttributeError):
            continue
    if len(keep) == len(lines) and path.read_bytes().endswith(b"\n") or not lines:
        return
    atomic_write_bytes(path, ("\n".join(keep) + "\n").encode() if keep else b"")
