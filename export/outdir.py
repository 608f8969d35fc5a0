"""Output folders that never lose a user's files.

Every command that writes a folder opens it as an :class:`OutputFolder`. A new or empty folder is used as is. A
folder that ndae wrote before carries a marker (``ndae-output.json``: the format name, the command and the list of
files it wrote); writing there again replaces those files, and on success removes the ones of that list that the
new output did not rewrite (frames of a longer earlier sequence). Any other non-empty folder is refused unless
``--overwrite``, which lets ndae write its own file names into it. In no mode is a file deleted that the marker does
not list, nor one overwritten that ndae did not write, unless ``--overwrite`` said so.

A group of files beside each other (``ndae render --out FILE.mp4`` writes FILE.mp4, FILE.gif, ...) is the same
thing with a marker of its own (``FILE.ndae-output.json``) and the group's names checked instead of emptiness.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

FORMAT = "ndae-output"
FORMAT_VERSION = 1
MARKER = "ndae-output.json"


class OutputError(ValueError):
    """An output path ndae must not or cannot write; the message is one line naming it."""


def _safe_relative(entry: object) -> str | None:
    """A marker entry as a relative POSIX path inside the folder, or None for anything else (absolute, ``..``)."""
    if not isinstance(entry, str) or not entry:
        return None
    p = PurePosixPath(entry)
    if p.is_absolute() or any(part in ("..", "") for part in p.parts) or "\\" in entry:
        return None
    return p.as_posix()


def read_marker(path: Path) -> frozenset[str] | None:
    """The files an earlier ndae output listed in its marker; None where ``path`` is not a readable ndae marker."""
    try:
        m = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(m, dict) or m.get("format") != FORMAT or not isinstance(m.get("written"), list):
        return None
    return frozenset(r for r in map(_safe_relative, m["written"]) if r is not None)


def written_by_ndae(p: Path) -> bool:
    """A sub-folder ndae wrote: an output with its own marker, or a run folder (its config names an ndae version)."""
    if not p.is_dir():
        return False
    if read_marker(p / MARKER) is not None:
        return True
    try:
        return "ndae_version" in json.loads((p / "config.json").read_text())
    except (OSError, UnicodeDecodeError, ValueError, TypeError):
        return False


def _mkdir(folder: Path, prefix: str) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(
            f"{prefix}{folder}: cannot create the folder ({e.strerror or e.__class__.__name__})"
        ) from None


def _probe_writable(folder: Path) -> None:
    """Fail early, before any work, where the folder (or the one it will be made in) is read-only."""
    try:
        fd, name = tempfile.mkstemp(prefix=".ndae-write-test-", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as e:
        raise OutputError(f"{folder}: cannot write here ({e.strerror or e.__class__.__name__})") from None


class OutputFolder:
    """A folder (or a group of files in one) being written by one command; see the module docstring.

    Use as a context manager: the marker is written on exit, listing what was written; stale files of the earlier
    output are removed only on success."""

    def __init__(self, root: Path, command: str, previous: frozenset[str], overwrite: bool, marker: str):
        self.root, self.command, self.previous, self.overwrite, self.marker = root, command, previous, overwrite, marker
        self.written: set[str] = set()

    @classmethod
    def open(
        cls,
        root: str | Path,
        command: str,
        *,
        overwrite: bool = False,
        option: str = "--out",
        group: Iterable[str] | None = None,
    ) -> OutputFolder:
        """Check ``root`` before any work is done. ``group``: the file names of a file group in ``root`` (its marker
        is named after the first one); None: ``root`` is the command's own folder."""
        root = Path(root)
        names = None if group is None else list(group)
        marker = MARKER if names is None else f"{Path(names[0]).stem}.{MARKER}"
        if root.exists() and not root.is_dir():
            raise OutputError(f"{option} {root}: is a file, not a folder")
        previous = read_marker(root / marker) if root.is_dir() else None
        if root.is_dir() and previous is None and not overwrite:
            if names is None:
                others = sorted(p.name for p in root.iterdir() if not written_by_ndae(p))
            else:
                others = [n for n in names if (root / n).exists()]
            if others:
                what = "is not empty" if names is None else f"already holds {others[0]}"
                raise OutputError(
                    f"{option} {root}: {what} and was not written by ndae (e.g. '{others[0]}'); choose a "
                    f"new or empty folder, or pass --overwrite to write ndae's files into it (nothing "
                    f"else there is touched)"
                )
        existing = root
        while not existing.exists():  # the folder is made on the first write: a failed command leaves nothing
            existing = existing.parent
        if not existing.is_dir():
            raise OutputError(f"{option} {root}: {existing} is a file, not a folder")
        _probe_writable(existing)
        return cls(root, command, previous or frozenset(), overwrite, marker)

    def path(self, rel: str) -> Path:
        """Claim ``rel`` (a relative POSIX path) for writing; its folder is created. A file already there that the
        earlier ndae output did not list is refused unless --overwrite."""
        rel = PurePosixPath(rel).as_posix()
        p = self.root / rel
        if p.exists() and rel not in self.previous and rel not in self.written and not self.overwrite:
            raise OutputError(
                f"{p}: exists and was not written by ndae; not overwritten (move it, or pass --overwrite)"
            )
        if p.is_dir():
            raise OutputError(f"{p}: is a folder where ndae writes a file")
        _mkdir(p.parent, "")
        self.written.add(rel)
        return p

    def sequence(self, sub: str, n: int, prefix: str = "frame", ext: str = "png") -> list[Path]:
        """Claim ``sub/prefix_0000.ext`` ... for ``n`` frames."""
        return [self.path(f"{sub}/{prefix}_{i:04d}.{ext}" if sub else f"{prefix}_{i:04d}.{ext}") for i in range(n)]

    def discard(self, rel: str) -> None:
        """Remove a file this command wrote for its own use only (resume data), and the folders it leaves empty."""
        rel = PurePosixPath(rel).as_posix()
        if rel in self.written:
            self.written.discard(rel)
            self._remove(self.root / rel)

    def _remove(self, p: Path) -> None:
        """Unlink ``p`` (one of ours) and the folders under the root it leaves empty."""
        p.unlink(missing_ok=True)
        parent = p.parent
        while parent != self.root and parent.is_dir() and not any(parent.iterdir()):
            parent.rmdir()
            parent = parent.parent

    def within(self, sub: str) -> Subfolder:
        """The same output seen from its folder ``sub``: a writer of one command's layout can fill a part of
        another's (the demo's ``sample/``), under this folder's one marker."""
        return Subfolder(self, sub)

    def stale(self) -> list[Path]:
        """Files of the earlier output that this one did not rewrite."""
        return [self.root / r for r in sorted(self.previous - self.written)]

    def close(self, ok: bool = True) -> None:
        """Write the marker; on success remove the stale files (and folders they leave empty)."""
        if ok:
            for p in self.stale():
                if p.is_file() or p.is_symlink():
                    self._remove(p)
            listed = self.written
        else:  # a failed run keeps the earlier files and lists both, so the next run can still replace them
            listed = self.written | {r for r in self.previous if (self.root / r).exists()}
        if not listed and not self.previous:  # nothing written, nothing to remember
            return
        from ndae.ode import __version__
        from ndae.ode.checkpoint import write_json

        body = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "command": self.command,
            "ndae_version": __version__,
            "written": sorted(listed),
        }
        write_json(self.root / self.marker, body)

    def __enter__(self) -> OutputFolder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(ok=exc_type is None)


def check_output_file(path: str | Path, fmt: str, *, overwrite: bool = False, option: str = "--out") -> Path:
    """A single JSON output file: new, one ndae wrote before (its ``format`` is ``fmt``), or --overwrite."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{option} {path}: is a folder; give a file name")
    if path.exists() and not overwrite:
        try:
            ours = json.loads(path.read_text()).get("format") == fmt
        except (OSError, UnicodeDecodeError, ValueError, AttributeError):
            ours = False
        if not ours:
            raise OutputError(
                f"{option} {path}: exists and was not written by ndae; choose another name or pass --overwrite"
            )
    _mkdir(path.parent, f"{option} ")
    _probe_writable(path.parent)
    return path


@dataclasses.dataclass(frozen=True)
class Subfolder:
    """A folder inside an :class:`OutputFolder`, with the same ``root`` / ``path`` / ``sequence``."""

    parent: OutputFolder
    sub: str

    @property
    def root(self) -> Path:
        return self.parent.root / self.sub

    def path(self, rel: str) -> Path:
        return self.parent.path(f"{self.sub}/{rel}")

    def sequence(self, sub: str, n: int, prefix: str = "frame", ext: str = "png") -> list[Path]:
        return self.parent.sequence(f"{self.sub}/{sub}" if sub else self.sub, n, prefix, ext)
