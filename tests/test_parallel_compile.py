"""A first run's compiling: kernels compiled at their first call with their declared
signature (sprayarm._jit), and kernels compiled in a second process whose cache files
this one loads (sprayarm._parallel_compile)."""

from __future__ import annotations

import importlib
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np
import pytest

from sprayarm import _jit, _parallel_compile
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
    """A package whose __init__ files leave a mark when run, with two kernels compiled at
    their first call in a subpackage: `twice` marked live, `thrice` not."""
    package = root / "pkg_beside"
    (package / "sub").mkdir(parents=True)
    mark = "import os\nfrom pathlib import Path\n(Path(__file__).parent / f'ran-{os.getpid()}').touch()\n"
    for folder in (package, package / "sub"):
        (folder / "__init__.py").write_text(mark)
    kernel = """
        import numba as nb
        from sprayarm._jit import njit_on_first_call

        @njit_on_first_call(nb.float64(nb.float64), live=True)
        def twice(x):
            return 2.0 * x

        @njit_on_first_call(nb.float64(nb.float64))
        def thrice(x):
            return 3.0 * x
    """
    (package / "sub" / "kern.py").write_text(textwrap.dedent(kernel))
    return package


def _forget(*names: str) -> None:
    for name in names:
        sys.modules.pop(name, None)
        _jit._DECLARED.pop(name, None)


def test_a_kernel_compiled_in_the_second_process_loads_here_from_the_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    package = _package(tmp_path)
    second = _parallel_compile._Second(
        package, ("pkg_beside.sub.kern",), later=("pkg_beside.sub.kern:thrice",)
    )
    monkeypatch.setattr(_jit, "BEFORE_COMPILE", [second.before_compile])
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        module: Any = importlib.import_module("pkg_beside.sub.kern")  # the name it was compiled under
        assert module.twice.signatures == []  # nothing compiled at import
        assert module.twice(1.5) == 3.0  # the first call waits for the second process
        assert second.done >= {"pkg_beside.sub.kern"}
        cache = package / "sub" / "__pycache__"
        assert list(cache.glob("kern.twice-*.nbi")) and list(cache.glob("kern.twice-*.nbc"))
        assert sum(module.twice.stats.cache_hits.values()) == 1  # loaded, not compiled here
        assert sum(module.twice.stats.cache_misses.values()) == 0
        assert not list(package.rglob(f"ran-{second.process.pid}"))  # it ran the module alone
        second.process.wait(timeout=120)  # then it compiles the later kernel, which ends it
        for _ in range(200):  # its files copied by the thread that reads its output
            if list(cache.glob("kern.thrice-*.nbi")):
                break
            time.sleep(0.05)
        assert list(cache.glob("kern.thrice-*.nbi")) and list(cache.glob("kern.thrice-*.nbc"))
        assert not list(cache.glob("*.part"))
    finally:
        second.close()
        _forget("pkg_beside.sub.kern", "pkg_beside.sub", "pkg_beside")
    assert not second.folder.exists()  # its own cache folder removed at the end


def test_load_compiles_a_modules_live_kernels_or_the_one_named(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _package(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(_jit, "BEFORE_COMPILE", [])
    try:
        module: Any = importlib.import_module("pkg_beside.sub.kern")
        assert _jit.load("pkg_beside.sub.kern") == ["twice"]
        assert module.twice.signatures and module.thrice.signatures == []
        assert _jit.load("pkg_beside.sub.kern", "thrice") == ["thrice"]
        assert module.thrice.signatures
        with pytest.raises(KeyError, match="no kernel 'four'"):
            _jit.load("pkg_beside.sub.kern", "four")
    finally:
        _forget("pkg_beside.sub.kern", "pkg_beside.sub", "pkg_beside")


def test_a_failing_second_process_leaves_the_compiling_to_this_one(tmp_path: Path) -> None:
    package = _package(tmp_path)
    (package / "sub" / "kern.py").write_text("raise ImportError('broken')\n")
    second = _parallel_compile._Second(package, ("pkg_beside.sub.kern",))
    second.wait_for("pkg_beside.sub.kern")  # returns: the process ended without the module
    assert second.done == set() and second.ended
    second.wait_for("pkg_beside.sub.kern")  # and returns at once from then on
    second.close()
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
    second.close()
    assert not second.folder.exists()
