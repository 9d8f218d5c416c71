"""A first run's compiling: kernels compiled at their first call with their declared
signature (sprayarm._jit), and modules compiled in a second process whose cache files
this one loads (sprayarm._parallel_compile)."""

from __future__ import annotations

import importlib
import sys
import textwrap
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np
import pytest

from sprayarm import _parallel_compile
from sprayarm._jit import njit_on_first_call

READ_ONLY = nb.types.Array(nb.float64, 1, "C", readonly=True)


@njit_on_first_call(nb.float64(READ_ONLY))
def _total(values):  # type: ignore[no-untyped-def]
    s = 0.0
    for v in values:
        s += v
    return s


@nb.njit(cache=True)
def _caller(values):  # type: ignore[no-untyped-def]
    return _total(values) + 1.0


def test_a_kernel_compiles_its_declared_signature_at_the_first_call_only() -> None:
    assert _total.signatures == []  # nothing compiled at import
    writable = np.array([1.0, 2.0, 3.0])
    assert _total(writable) == 6.0  # a writable array goes to the read-only signature
    assert _total.signatures == [(READ_ONLY,)]
    assert _caller(writable) == 7.0  # from another kernel: the same overload
    assert _total.signatures == [(READ_ONLY,)]
    with pytest.raises(TypeError, match="No matching definition"):
        _total(np.array([1, 2, 3]))  # int64: no new compile, as with nb.njit(signature)
    assert _total.signatures == [(READ_ONLY,)]


def _package(root: Path) -> Path:
    """A package whose __init__ files leave a mark when run, with one cached kernel in a
    subpackage."""
    package = root / "pkg_beside"
    (package / "sub").mkdir(parents=True)
    mark = "from pathlib import Path\n(Path(__file__).parent / 'ran').touch()\n"
    for folder in (package, package / "sub"):
        (folder / "__init__.py").write_text(mark)
    kernel = """
        import numba as nb

        @nb.njit(nb.float64(nb.float64), cache=True)
        def twice(x):
            return 2.0 * x
    """
    (package / "sub" / "kern.py").write_text(textwrap.dedent(kernel))
    return package


def test_a_module_compiled_in_the_second_process_loads_here_from_the_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    package = _package(tmp_path)
    second = _parallel_compile._Second(package, ("pkg_beside.sub.kern",))
    folder = second.folder
    second.wait_for("pkg_beside.sub.kern")
    assert second.done == {"pkg_beside.sub.kern"}
    cache = package / "sub" / "__pycache__"
    assert list(cache.glob("kern.twice-*.nbi")) and list(cache.glob("kern.twice-*.nbc"))
    assert not folder.exists()  # its own cache folder removed once all was passed on
    assert second not in sys.meta_path
    assert not list(package.rglob("ran"))  # the second process ran the module alone
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        module: Any = importlib.import_module("pkg_beside.sub.kern")  # the name it was compiled under
        assert module.twice(1.5) == 3.0
        assert sum(module.twice.stats.cache_hits.values()) == 1  # loaded, not compiled here
        assert sum(module.twice.stats.cache_misses.values()) == 0
    finally:
        for name in ("pkg_beside.sub.kern", "pkg_beside.sub", "pkg_beside"):
            sys.modules.pop(name, None)


def test_a_failing_second_process_leaves_the_compiling_to_this_one(tmp_path: Path) -> None:
    package = _package(tmp_path)
    (package / "sub" / "kern.py").write_text("raise ImportError('broken')\n")
    second = _parallel_compile._Second(package, ("pkg_beside.sub.kern",))
    second.wait_for("pkg_beside.sub.kern")  # returns: the process ended without the module
    assert second.done == set()
    assert not list((package / "sub").glob("__pycache__/*.nbi"))
    assert not second.folder.exists()


def test_a_warm_cache_starts_no_second_process() -> None:
    import sprayarm.resolve.limits  # noqa: F401  (its kernels cached by now)

    assert not _parallel_compile._cold()


def test_a_silent_second_process_is_stopped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    package = _package(tmp_path)
    (package / "sub" / "kern.py").write_text("import time\ntime.sleep(60)\n")
    monkeypatch.setattr(_parallel_compile, "SILENT_S", 2.0)
    second = _parallel_compile._Second(package, ("pkg_beside.sub.kern",))
    second.wait_for("pkg_beside.sub.kern")  # returns after SILENT_S, not after the 60 s
    assert second.process.returncode is not None
    assert second.done == set()
    assert not second.folder.exists()
