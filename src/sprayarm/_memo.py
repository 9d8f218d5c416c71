"""Per-process memos of what is the same for every run of a robot or a scenario.

A `Memo` keeps the latest values made by a loader under their keys (at most `size`, the
least recently used dropped first). A value made from files (a robot description, its
hydraulics, a recorded stream) is kept with the bytes of every file read while it was
made, through `_validate.read_bytes` (recorded here by `note_read`) or named by the
caller, and is given again only while each of those files still holds the same bytes
(a file edited, removed or unreadable makes it again, with the loader's own errors).
A value made from its key alone (a start pose solved for a robot and a pose) is kept as
it is. Exceptions are not kept.

The values are shared by every caller: only immutable ones belong here (frozen
dataclasses, read-only arrays). A key holds its robot (compared by identity), so a key
never matches another robot that took a freed one's id.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable
from pathlib import Path
from typing import Generic, TypeVar

Value = TypeVar("Value")

# the reads of the loaders running now (one list each; reads of other threads meanwhile
# only add files to check)
_recording: list[list[tuple[str, bytes]]] = []


def note_read(path: str | os.PathLike[str], data: bytes) -> None:
    """A file read (its whole content) by a loader: a dependency of the values being made."""
    if _recording:
        name = os.path.abspath(path)
        for reads in list(_recording):
            reads.append((name, data))


def _content(name: str) -> bytes | None:
    try:
        with open(name, "rb") as handle:
            return handle.read()
    except OSError:
        return None


def _unchanged(files: tuple[tuple[str, bytes], ...]) -> bool:
    return all(_content(name) == data for name, data in files)


class Memo(Generic[Value]):
    """The latest `size` values of a loader by key (module docstring)."""

    def __init__(self, size: int = 16) -> None:
        self._size = size
        self._entries: OrderedDict[Hashable, tuple[Value, tuple[tuple[str, bytes], ...]]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, load: Callable[[], Value], *, files: Iterable[str | Path] = ()) -> Value:
        """The value of `key`: kept, while its files hold the same bytes, else load()
        (kept for the next call). files: files that load() reads other than through
        _validate.read_bytes."""
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None:
                self._entries.move_to_end(key)
        if entry is not None and _unchanged(entry[1]):
            for name, data in entry[1]:  # a loader running now depends on them too
                note_read(name, data)
            return entry[0]
        named = [(os.path.abspath(f), _content(os.path.abspath(f))) for f in files]
        reads: list[tuple[str, bytes]] = []
        _recording.append(reads)
        try:
            value = load()
        finally:
            _recording.remove(reads)
        if any(data is None for _, data in named):
            return value  # a named file that cannot be read: nothing to check it by
        depends = dict(reads)
        depends.update((name, data) for name, data in named if data is not None)
        with self._lock:
            self._entries[key] = (value, tuple(depends.items()))
            self._entries.move_to_end(key)
            while len(self._entries) > self._size:
                self._entries.popitem(last=False)
        return value

    def clear(self) -> None:
        """Forget every value."""
        with self._lock:
            self._entries.clear()


class Same:
    """A part of a key compared by identity (an object without a usable hash, such as a
    dataclass holding arrays); it holds the object, so its id is not taken by another."""

    __slots__ = ("value",)

    def __init__(self, value: object) -> None:
        self.value = value

    def __hash__(self) -> int:
        return id(self.value)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Same) and other.value is self.value
