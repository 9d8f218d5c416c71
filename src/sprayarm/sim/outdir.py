"""Output folders that are written whole or not at all.

`output_folder(out)` is what every command that writes a folder uses (`sprayarm run`,
`layer`, `compare`). On entry, before any work, it checks `out`, takes its lock and
makes a fresh, empty folder beside it for the files; when the block ends normally it
renames that folder into place:

    parent/.NAME.lock          the lock (fcntl.flock), holding the pid of the run
    parent/.NAME.new-XXXXXXXX  the fresh folder the files are written into
    parent/.NAME.old-XXXXXXXX  the previous folder, moved aside while the new one is
                               renamed into place, then deleted

Until the rename `out` holds the previous result whole: a run that fails, is
interrupted or killed while it writes leaves it as it was, and a folder never mixes the
files of two runs. A second run into the same `out` is refused while the first holds the
lock. Nothing inside `out` is followed or opened for writing: the fresh folder has no
links, and the previous folder is deleted entry by entry (a symbolic link in it is
removed, never followed). `out` itself must not be a symbolic link.

A folder is only replaced when sprayarm wrote everything in it (its `.sprayarm-files`
lists them, or each name is one sprayarm writes) or it is empty; any other file in it
refuses the run, so that `--out` pointing at a folder of other files never deletes them.
The leftovers of a killed run (a fresh folder, or the previous folder moved aside just
before the kill) are cleaned up or put back by the next run into the same `out`.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import secrets
import shutil
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from sprayarm import __version__
from sprayarm.errors import InputError

#: The list of the files a run wrote, in every output folder.
MANIFEST = ".sprayarm-files"
#: The names sprayarm writes into its output folders (a folder written before MANIFEST
#: existed is recognised by these).
OUTPUT_NAMES = frozenset(
    {
        "summary.json",
        "timeseries.csv",
        "timeseries.parquet",
        "report.html",
        "scan_before.las",
        "scan_after.las",
        "thickness.las",
        "thickness.ply",
        "thickness.csv",
        "thickness.html",
        "comparison.json",
        "comparison.md",
    }
)
_LISTED_MAX = 5  # foreign names quoted in a refusal


@dataclass(frozen=True)
class OutputFolder:
    """Where a command writes: `staging`, a fresh empty folder beside `path`, renamed to
    `path` when the command completes."""

    path: Path  # the output folder (absolute, its parent resolved)
    staging: Path  # the fresh folder the files are written into

    def final(self, staged: Path) -> Path:
        """Where a file written into `staging` will be once the folder is in place."""
        return self.path / Path(staged).relative_to(self.staging)

    def final_paths(self, files: Mapping[str, Path]) -> dict[str, Path]:
        """`final` of each file of a writer's {kind: path}."""
        return {kind: self.final(path) for kind, path in files.items()}


@contextlib.contextmanager
def output_folder(out: str | os.PathLike[str]) -> Iterator[OutputFolder]:
    """Check and lock `out`, yield a fresh folder to write into, rename it to `out` when
    the block completes (module docstring). Raises InputError, before any work, when
    `out` is a symbolic link, a file, cannot be created, holds files sprayarm did not
    write, is the current folder or holds it, or is in use by another sprayarm run. An
    exception inside the block removes the fresh folder and leaves `out` as it was."""
    given = os.fspath(out)
    absolute = Path(os.path.abspath(given))
    if not absolute.name:
        raise InputError(f"--out {given!r}: the root folder cannot be an output folder; name a folder")
    if absolute.is_symlink():
        raise InputError(
            f"--out {given}: a symbolic link (to {os.readlink(absolute)}); give the folder itself,"
            " sprayarm does not write through links"
        )
    if absolute.exists() and not absolute.is_dir():
        raise InputError(f"--out {given}: a file, not a folder; choose a folder name")
    parent = absolute.parent.resolve()
    folder = parent / absolute.name
    cwd = Path.cwd().resolve()
    if cwd == folder or folder in cwd.parents:
        raise InputError(
            f"--out {given}: the current folder or one holding it; it would be replaced, choose another"
        )
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        blocking = next((p for p in (parent, *parent.parents) if p.exists() and not p.is_dir()), None)
        reason = f"{blocking} is a file" if blocking is not None else err.strerror
        raise InputError(f"--out {given}: its folder {parent} cannot be created: {reason}") from None
    lock = _Lock(parent / f".{folder.name}.lock", given)
    try:
        _recover(parent, folder)
        _check_replaceable(folder, given)
        staging = _fresh_folder(parent, f".{folder.name}.new-", given)
        try:
            yield OutputFolder(folder, staging)
            _check_replaceable(folder, given, during=True)
            _commit(staging, folder, parent)
        except BaseException:
            _remove(staging)
            raise
    finally:
        lock.release()


class _Lock:
    """An exclusive flock on `path`, which holds the pid of the run that took it."""

    def __init__(self, path: Path, given: str) -> None:
        self.path = path
        while True:  # again if the lock file was removed by the run that held it
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
            except OSError as err:
                raise InputError(
                    f"--out {given}: the lock file {path} cannot be created: {err.strerror}"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
                os.close(fd)
                raise InputError(f"{given} is in use by another sprayarm run (pid {holder})") from None
            if self._same_file(fd):
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self.fd = fd

    def _same_file(self, fd: int) -> bool:
        try:
            on_disk = os.stat(self.path, follow_symlinks=False)
        except FileNotFoundError:
            return False
        held = os.fstat(fd)
        return (on_disk.st_dev, on_disk.st_ino) == (held.st_dev, held.st_ino)

    def release(self) -> None:
        """Remove the lock file (still holding the lock, so that a waiting run opens a new
        one) and release it."""
        if self.fd < 0:
            return
        if self._same_file(self.fd):
            with contextlib.suppress(OSError):
                os.unlink(self.path)
        os.close(self.fd)
        self.fd = -1


def _leftovers(parent: Path, folder: Path, kind: str) -> list[Path]:
    """The `.NAME.new-*` or `.NAME.old-*` folders of earlier runs, oldest first."""
    prefix = f".{folder.name}.{kind}-"
    found = [Path(entry.path) for entry in os.scandir(parent) if entry.name.startswith(prefix)]
    return sorted(found, key=lambda path: path.lstat().st_mtime)


def _recover(parent: Path, folder: Path) -> None:
    """Under the lock: put back the previous folder of a run killed between moving it
    aside and renaming its own into place, and remove what killed runs left."""
    old = _leftovers(parent, folder, "old")
    if old and not os.path.lexists(folder) and old[-1].is_dir() and not old[-1].is_symlink():
        os.rename(old.pop(), folder)
    for leftover in old + _leftovers(parent, folder, "new"):
        _remove(leftover)


def _written_by_sprayarm(folder: Path) -> frozenset[str]:
    """The names the folder's MANIFEST lists (none when it is missing, a link or unreadable)."""
    try:
        fd = os.open(folder / MANIFEST, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return frozenset()
    try:
        with os.fdopen(fd, encoding="utf-8") as file:
            names = json.load(file).get("files", [])
    except (OSError, ValueError, AttributeError):
        return frozenset()
    return frozenset(name for name in names if isinstance(name, str))


def _check_replaceable(folder: Path, given: str, *, during: bool = False) -> None:
    """InputError when `folder` holds an entry sprayarm did not write (or a folder)."""
    if not os.path.lexists(folder):
        return
    if folder.is_symlink() or not folder.is_dir():
        raise InputError(f"--out {given}: became a link or a file during the run; nothing was written")
    known = OUTPUT_NAMES | _written_by_sprayarm(folder) | {MANIFEST}
    try:
        with os.scandir(folder) as entries:
            foreign = sorted(
                entry.name
                for entry in entries
                if entry.name not in known or entry.is_dir(follow_symlinks=False)
            )
    except OSError as err:
        raise InputError(f"--out {given}: cannot be read: {err.strerror}") from None
    if not foreign:
        return
    listed = ", ".join(foreign[:_LISTED_MAX]) + (", ..." if len(foreign) > _LISTED_MAX else "")
    if during:
        raise InputError(
            f"--out {given}: {listed} appeared in it during the run; it is left as it was and the new"
            " files are not kept"
        )
    raise InputError(
        f"--out {given}: holds files sprayarm did not write ({listed}); sprayarm replaces the whole"
        " folder, so choose another or empty it"
    )


def _fresh_folder(parent: Path, prefix: str, given: str) -> Path:
    """A new empty folder parent/prefixXXXXXXXX (permissions from the umask)."""
    while True:
        path = parent / f"{prefix}{secrets.token_hex(4)}"
        try:
            path.mkdir()
        except FileExistsError:
            continue
        except OSError as err:
            raise InputError(f"--out {given}: cannot write into {parent}: {err.strerror}") from None
        return path


def _commit(staging: Path, folder: Path, parent: Path) -> None:
    """The manifest, everything on disk, then the previous folder aside, the new one in
    its place, the previous one deleted."""
    with os.scandir(staging) as entries:
        names = sorted(entry.name for entry in entries)
    manifest = {"written_by": f"sprayarm {__version__}", "files": names}
    (staging / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    for name in [*names, MANIFEST]:
        _sync(staging / name)
    _sync(staging)
    aside = None
    if os.path.lexists(folder):
        aside = parent / f".{folder.name}.old-{secrets.token_hex(4)}"
        os.rename(folder, aside)
    try:
        os.rename(staging, folder)
    except OSError:
        if aside is not None:
            os.rename(aside, folder)
        raise
    _sync(parent)
    if aside is not None:
        _remove(aside)


def _sync(path: Path) -> None:
    """fsync a file or folder (not following a link)."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _remove(path: Path) -> None:
    """Delete a file, link or folder; a folder's links are removed, never followed."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
