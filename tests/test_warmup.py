"""The first run's compile line: kernels of sprayarm compiled in this process are counted
from Numba's compile events, shown on a terminal only, and the command's real-time factor
says what the compiling cost."""

from __future__ import annotations

import io
import sys
import types
from collections.abc import Callable
from typing import Any

import numba as nb
import pytest

from sprayarm import _warmup, cli


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _fresh_kernel(module: str) -> Callable[..., Any]:
    """A new njit function of `module` (not cached) that calls another one: one outermost
    compile with a nested one."""
    namespace: dict[str, Any] = {"nb": nb}
    source = "def inner(x):\n    return x * 2.0 + 1.0\ndef outer(x):\n    return inner(x) - 1.0\n"
    exec(compile(source, f"<{module}>", "exec"), namespace)  # a probe for the compile events
    for name in ("inner", "outer"):
        function = namespace[name]
        function.__module__ = module
        namespace[name] = nb.njit(function)
    return types.SimpleNamespace(**namespace).outer  # type: ignore[no-any-return]


def test_a_compile_of_a_sprayarm_kernel_is_counted_once_with_what_it_calls() -> None:
    before = _warmup.compiled()
    kernel = _fresh_kernel("sprayarm.probe")
    assert kernel(1.5) == 3.0
    after = _warmup.compiled()
    assert after.kernels == before.kernels + 1  # inner compiled inside outer: not counted apart
    assert after.names[-1] == "probe.outer"
    assert after.seconds > before.seconds
    assert kernel(2.5) == 5.0  # compiled now: no new compile
    assert _warmup.compiled().kernels == after.kernels


def test_other_compiles_are_not_counted() -> None:
    before = _warmup.compiled()
    assert _fresh_kernel("somebody.else")(1.0) == 2.0
    assert _warmup.compiled() == before


def test_nothing_is_printed_off_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    quiet = io.StringIO()
    monkeypatch.setattr(sys, "stderr", quiet)
    _fresh_kernel("sprayarm.probe_quiet")(1.0)
    _warmup.finish()
    assert quiet.getvalue() == ""


def test_on_a_terminal_a_status_line_while_compiling_and_one_line_at_the_end(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    _fresh_kernel("sprayarm.probe_shown")(1.0)
    shown = terminal.getvalue()
    assert f"\r{_warmup.PREFIX}: " in shown and "now probe_shown.outer ..." in shown
    assert shown.endswith("\r\x1b[K")  # erased once compiled: the next output starts clean
    done = _warmup.finish()
    last = terminal.getvalue()[len(shown) :]
    assert last.startswith(f"\rsprayarm: compiled {done.kernels} kernels in ")
    assert last.endswith("cache)\x1b[K\n")
    _warmup.finish()  # once only
    assert terminal.getvalue()[len(shown) + len(last) :] == ""


def test_the_real_time_factor_of_a_first_run_counts_its_compiling(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_warmup, "compiled", lambda: _warmup.Compiled(0, 0.0, ()))
    assert cli.first_run_factor(30.0, 150.0) == "150x real time"
    monkeypatch.setattr(_warmup, "compiled", lambda: _warmup.Compiled(12, 40.0, ("a",) * 12))
    monkeypatch.setattr(_warmup, "STARTED", _warmup.time.perf_counter() - 60.0)  # 60 s since import
    text = cli.first_run_factor(30.0, 150.0, " end to end")
    assert text.startswith("0.5x real time in this first run (40 s of its 60 s compiling kernels")
    assert "150x" not in text  # the loop's figure would hide the compiling (or count part of it)


def test_progress_says_what_is_done_and_what_compiles_now() -> None:
    """While a kernel compiles, progress() names it (the page of the station shows it);
    after, it counts it and names none."""
    import threading
    import time

    seen: list[_warmup.Progress] = []
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            seen.append(_warmup.progress())
            time.sleep(0.001)

    before = _warmup.progress()
    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        _fresh_kernel("sprayarm.probe_progress")(1.0)
    finally:
        stop.set()
        watcher.join()
    after = _warmup.progress()
    assert after.kernels == before.kernels + 1 and after.current == "" and after.seconds > before.seconds
    assert "probe_progress.outer" in {p.current for p in seen}
