"""A live session compiles or loads every kernel before its paced loop starts: inside
it, nothing compiles and nothing loads from the disk cache (either would hold the
interpreter lock for milliseconds to seconds). The kernels compiled at their first
call that a live session may call are loaded by LiveController.warm
(sprayarm._jit.load_live); on a first run some of them come from a second process."""

from __future__ import annotations

import sqlite3
import sys
from pathlib import Path
from typing import Any

import pytest
from numba.core import event
from numba.core.registry import CPUDispatcher

from sprayarm import _jit
from sprayarm.runtime.controller import LiveController
from sprayarm.runtime.session import run_headless


def _dispatchers() -> list[Any]:
    found: dict[int, Any] = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("sprayarm") or module is None:
            continue
        for value in list(vars(module).values()):
            if isinstance(value, CPUDispatcher):
                found[id(value)] = value
    return list(found.values())


def _loaded(dispatchers: list[Any]) -> dict[str, int]:
    """Per kernel: its overloads and the cache's hits and misses so far."""
    counts = {}
    for d in dispatchers:
        stats = d.stats
        counts[f"{d.py_func.__module__}.{d.py_func.__name__}"] = (
            len(d.overloads) + sum(stats.cache_hits.values()) + sum(stats.cache_misses.values())
        )
    return counts


class _Compiles(event.Listener):
    def __init__(self) -> None:
        self.names: list[str] = []

    def on_start(self, ev: Any) -> None:
        function = getattr(ev.data.get("dispatcher"), "py_func", None)
        self.names.append(f"{getattr(function, '__module__', '?')}.{getattr(function, '__name__', '?')}")

    def on_end(self, ev: Any) -> None:
        pass


def test_after_warm_every_live_kernel_of_first_call_is_loaded() -> None:
    controller = LiveController()
    controller.warm()
    missing = [
        f"{module}.{name}"
        for module, kernels in _jit._DECLARED.items()
        for name, (_, live) in kernels.items()
        if live and not getattr(sys.modules[module], name).signatures
    ]
    assert not missing
    assert any(live for kernels in _jit._DECLARED.values() for _, live in kernels.values())
    controller.shutdown()


def test_nothing_compiles_or_loads_inside_a_session_with_measuring_and_spraying(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    after_warm: dict[str, Any] = {}
    compiles = _Compiles()
    warm = LiveController.warm

    def warm_then_watch(self: LiveController) -> None:
        warm(self)
        after_warm["dispatchers"] = _dispatchers()
        after_warm["counts"] = _loaded(after_warm["dispatchers"])
        event.register("numba:compile", compiles)

    monkeypatch.setattr(LiveController, "warm", warm_then_watch)
    try:
        run_headless(32.0, tmp_path / "s", paced=False)  # the built-in operator's whole script
    finally:
        event.unregister("numba:compile", compiles)
    db = sqlite3.connect(tmp_path / "s" / "protocol.sqlite")
    kinds = {k for (k,) in db.execute("SELECT kind FROM events")}
    db.close()
    assert {"measuring_started", "scan", "measuring_stopped", "pump_on", "spray_pass", "mode_change"} <= kinds
    now = _loaded(after_warm["dispatchers"])
    changed = {k: (after_warm["counts"][k], v) for k, v in now.items() if v != after_warm["counts"][k]}
    assert not changed, changed
    assert [n for n in compiles.names if n.startswith("sprayarm")] == []
