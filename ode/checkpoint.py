"""Run folders and checkpoints. Our files are data (JSON + arrays), never pickles.

A checkpoint is one file: a magic line, a JSON header (iteration, learning-rate schedule state, ...), then the
array leaves of (model, optimiser state, online ODE state) written by ``equinox.tree_serialise_leaves``. It is
written to a temporary file and renamed, so a crash never leaves a half-written checkpoint behind.
"""

from __future__ import annotations

import io
import json
import os
import struct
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
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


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
        tree = eqx.tree_deserialise_leaves(io.BytesIO(rest), like)
    except Exception as e:
        msg = str(e).splitlines()[0] if str(e) else e.__class__.__name__
        raise RunError(f"{path}: corrupt or incompatible checkpoint ({msg})") from None
    return header, tree


def read_config(run: Path) -> dict[str, Any]:
    p = Path(run) / CONFIG
    if not p.is_file():
        raise RunError(f"{run}: not a run folder (no {CONFIG})")
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise RunError(f"{p}: not valid JSON ({e.msg} at line {e.lineno})") from None


def check_kind(run: Path, kind: str) -> dict[str, Any]:
    """The run's config, or a one-line error when the run folder holds another kind of run."""
    saved = read_config(run)
    if saved.get("kind") != kind:
        raise RunError(f"{Path(run) / CONFIG}: this run is of kind '{saved.get('kind')}', not '{kind}'")
    return saved


def write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(Path(path), (json.dumps(obj, indent=2) + "\n").encode())


def truncate_log(path: Path, upto_iter: int) -> None:
    """Keep only log lines of iterations before ``upto_iter`` (used on resume)."""
    if not path.is_file():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line).get("iter", -1) < upto_iter:
                keep.append(line)
        except json.JSONDecodeError:
            continue
    atomic_write_bytes(path, ("\n".join(keep) + "\n").encode() if keep else b"")
