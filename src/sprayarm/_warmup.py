"""The kernels compiled in this process, and the first run's "compiling kernels" line.

Numba compiles a kernel when its disk cache holds no entry for it (a fresh install, a
changed source file, another Numba or Python version) and loads it from the cache in
milliseconds afterwards. A compile is what Numba announces as a "numba:compile" event
(a cache hit is not one), so the compiles counted here are exactly the cache misses.

`watch()`, called when `import sprayarm` imports this module (before any kernel),
listens for them: `compiled()` says how many kernels of sprayarm were compiled and how
long it took (the `sprayarm` command adds it to its real-time factor). When stderr is a
terminal, a status line shows what is being compiled while it is ("sprayarm: compiling
kernels (first run only): ..."), and `finish()` (called by the command before it prints
its results) ends it with one line of what it cost. Off a terminal nothing is printed:
logs and pipes get results only, like the progress bars of `run` and `compare`.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, NamedTuple, TextIO

STARTED = time.perf_counter()  # when sprayarm was first imported [s, perf_counter]
TICK_S = 1.0  # the status line's refresh while one kernel compiles [s]
PREFIX = "sprayarm: compiling kernels (first run only)"


class Compiled(NamedTuple):
    """The kernels of sprayarm compiled in this process so far."""

    kernels: int  # outermost compiles of sprayarm functions (each with what it inlines and calls)
    seconds: float  # wall time spent in them [s]
    names: tuple[str, ...]  # their names, in order


class _State:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.depth = 0  # nesting of compile events (a kernel compiles what it calls)
        self.started = 0.0  # start of the outermost compile in progress
        self.current = ""  # its name
        self.count = 0
        self.seconds = 0.0
        self.names: list[str] = []
        self.shown = False  # the status line was shown at least once
        self.ticker: threading.Thread | None = None
        self.stream: TextIO | None = None  # None: sys.stderr at the time of each write


_STATE = _State()
_WATCHING: list[Any] = []  # the registered listener (at most one)


def _name_of(event: Any) -> str | None:
    """'module.function' of a sprayarm function being compiled, else None."""
    data = getattr(event, "data", None) or {}
    function = getattr(data.get("dispatcher"), "py_func", None)
    module = getattr(function, "__module__", "") or ""
    if not module.startswith("sprayarm."):
        return None
    return f"{module.removeprefix('sprayarm.')}.{getattr(function, '__qualname__', '?')}"


def _stream() -> TextIO:
    return _STATE.stream if _STATE.stream is not None else sys.stderr


def _on_terminal() -> bool:
    try:
        return bool(_stream().isatty())
    except (AttributeError, ValueError):  # closed or replaced by an object without isatty
        return False


def _write(text: str) -> None:
    try:
        stream = _stream()
        stream.write(text)
        stream.flush()
    except (AttributeError, ValueError, OSError):  # a closed stream: the line is not essential
        pass


def _status(now: float) -> str:
    state = _STATE
    done = f"{state.count} done, " if state.count else ""
    spent = state.seconds + (now - state.started if state.depth else 0.0)
    return f"\r{PREFIX}: {done}{spent:.0f} s, now {state.current} ...\x1b[K"


def _tick() -> None:
    """Refresh the status line every TICK_S while a kernel compiles; ends between compiles."""
    while True:
        time.sleep(TICK_S)
        with _STATE.lock:
            if not _STATE.depth:
                _STATE.ticker = None
                return
            _write(_status(time.perf_counter()))


def _start(event: Any) -> None:
    _started(_name_of(event))


def _started(name: str | None) -> None:
    state = _STATE
    with state.lock:
        state.depth += 1
        if state.depth != 1:
            return
        state.current = name or ""
        state.started = time.perf_counter()
        if name is None or not _on_terminal():
            return
        state.shown = True
        _write(_status(state.started))
        if state.ticker is None:
            state.ticker = threading.Thread(target=_tick, name="sprayarm-compile-status", daemon=True)
            state.ticker.start()


def _end(event: Any) -> None:
    _ended(None if _name_of(event) is None else [_STATE.current])


def _ended(names: list[str] | None) -> None:
    """The outermost compile ended: `names` are the kernels it compiled (None: not sprayarm's)."""
    state = _STATE
    with state.lock:
        state.depth = max(state.depth - 1, 0)
        if state.depth or names is None:
            return
        state.count += len(names)
        state.seconds += time.perf_counter() - state.started
        state.names.extend(names)
        if state.shown:
            _write("\r\x1b[K")  # the line erased: what the program prints next starts clean


def waiting(what: str) -> None:
    """This process waits for kernels compiled in a second one (sprayarm._parallel_compile):
    shown and timed as a compile of `what` until `waited`."""
    _started(what)


def waited(names: list[str]) -> None:
    """The wait begun by `waiting` ended; `names` are the kernels the second process
    compiled meanwhile (counted here: this process loads them from the cache)."""
    _ended(names)


def watch() -> None:
    """Count the compiles of sprayarm's kernels from now on (idempotent)."""
    if _WATCHING:
        return
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, event: Any) -> None:
            _start(event)

        def on_end(self, event: Any) -> None:
            _end(event)

    listener = _Listener()
    event.register("numba:compile", listener)  # type: ignore[no-untyped-call]
    _WATCHING.append(listener)


class Progress(NamedTuple):
    """The compiles of this process so far, for a page that shows them while it waits."""

    kernels: int  # outermost compiles of sprayarm functions finished
    seconds: float  # spent in them, the one under way included [s]
    current: str  # the one under way ('' between compiles)


def progress() -> Progress:
    """The kernels compiled so far and the one compiling now."""
    state = _STATE
    with state.lock:
        busy = state.depth > 0
        spent = state.seconds + (time.perf_counter() - state.started if busy else 0.0)
        return Progress(state.count, spent, state.current if busy else "")


def compiled() -> Compiled:
    """The kernels compiled in this process so far (a compile in progress not included)."""
    with _STATE.lock:
        return Compiled(_STATE.count, _STATE.seconds, tuple(_STATE.names))


def finish() -> Compiled:
    """End the status line: on a terminal, one line saying how many kernels were compiled
    in how many seconds (nothing when none was). Returns `compiled()`."""
    done = compiled()
    if done.kernels and _STATE.shown and _on_terminal():
        _write(
            f"\rsprayarm: compiled {done.kernels} kernels in {done.seconds:.0f} s (first run only: the next"
            " runs load them from the cache)\x1b[K\n"
        )
        _STATE.shown = False
    return done


watch()
