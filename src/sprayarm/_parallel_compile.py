"""A first run compiles on two cores: some kernel modules in a second process.

Numba compiles one kernel after the other on one core, and the kernels with explicit
signatures compile when their module is imported. On a first run (their disk cache
empty) `start()` lets a second Python process import the modules of `SECOND` (the ones
a command imports last: the limits QP and the tunnel's kernels) while this
process compiles the others; when this process comes to import one of them, it waits
until the second process has compiled it, copies the cache files it wrote, and loads
the kernels from them in milliseconds.

The second process writes to a cache folder of its own (NUMBA_CACHE_DIR, a temporary
folder): two processes writing one function's index file at the same time could lose
an entry or pair an index with another signature's data. Only the files of functions
that this process's cache does not hold yet are copied, each index after its data (a
missing data file makes Numba compile again: never a wrong kernel). The second process
runs the kernel modules alone, without the package's `__init__` (which would compile
this process's share too). If it fails or is slow, nothing changes but the time: this
process compiles whatever was not copied. SPRAYARM_PARALLEL_COMPILE=0 in the environment
compiles everything in this process, as before.
"""

from __future__ import annotations

import atexit
import importlib.abc
import json
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import IO, Any

# the modules compiled in the second process, in the order a command imports them. The
# split balances the two: this process compiles the robot's, the null-space, Newton-
# Raphson, settling and wall-model kernels (about 17 s of CPU on the 2-core machine),
# the second one the limits QP (about 9 s, and the robot kernels it imports again) and,
# while this one compiles the spray kernels (modules between them in the import order,
# 4 s), the tunnel wall's and the ray cast's (about 9 s)
SECOND = (
    "sprayarm.resolve.limits",
    "sprayarm.tunnel._wall_kernels",
    "sprayarm.tunnel._ray_kernels",
)
SILENT_S = 600.0  # [s] the longest wait for the second process's next module, then this one compiles
PACKAGE = Path(__file__).parent  # as this process imports the package (the cache files are per path)
# a kernel with a signature of the modules this process compiles first: when its cache
# entry is missing, this is a first run (a fresh install, another Numba)
FIRST = ("sprayarm.resolve.kernels", "kernels.newton_kernel-")
# one of each SECOND module: its index file tells a warm cache
PROBE = {
    "sprayarm.resolve.limits": "limits.limits_step_kernel-",
    "sprayarm.tunnel._wall_kernels": "_wall_kernels.wall_cast_kernel-",
    "sprayarm.tunnel._ray_kernels": "_ray_kernels.cast_serial_kernel-",
}

# the second process: the package and its subpackages as bare namespaces (their
# __init__ files not run), then each module imported; a line for each: its name and the
# kernels compiled so far (sprayarm._warmup, loaded from its file, counts them there too)
CHILD = """
import importlib, importlib.util, json, sys, types
from pathlib import Path
root = Path(sys.argv[2])
for folder in [root, *sorted(p.parent for p in root.rglob("__init__.py") if p.parent != root)]:
    name = ".".join([root.name, *folder.relative_to(root).parts])
    module = types.ModuleType(name)
    module.__path__ = [str(folder)]
    sys.modules[name] = module
spec = importlib.util.spec_from_file_location("sprayarm._warmup", sys.argv[1])
_warmup = importlib.util.module_from_spec(spec)
sys.modules["sprayarm._warmup"] = _warmup
spec.loader.exec_module(_warmup)
for name in sys.argv[3:]:
    importlib.import_module(name)
    print(json.dumps([name, _warmup.compiled().names]), flush=True)
"""


def _source(module: str) -> Path:
    parts = module.split(".")[1:]
    return PACKAGE.joinpath(*parts).with_suffix(".py")


def _cache_dir(source: Path) -> Path | None:
    """The folder where Numba caches the kernels of `source` in this process."""
    from numba.core import caching

    locator_class: Any
    for locator_class in caching.CacheImpl._locator_classes:
        locator = locator_class.from_function(_cache_dir, str(source))
        if locator is not None:
            return Path(locator.get_cache_path())
    return None


def _cached(module: str, probe: str) -> bool | None:
    """Whether the cache holds the kernel `probe` of `module`; None: no cache at all."""
    folder = _cache_dir(_source(module))
    return None if folder is None else any(folder.glob(f"{probe}*.nbi"))


def _cold() -> bool:
    """True on a first run: this process's first kernels and some SECOND ones not cached.
    (When only SECOND ones are missing, this process compiles them itself: a process
    that never imports them, `import sprayarm` alone, then starts no second one.)"""
    if _cached(*FIRST) is not False:
        return False
    return any(_cached(module, probe) is False for module, probe in PROBE.items())


class _Second(importlib.abc.MetaPathFinder):
    """The second process, and the import hook that waits for its modules."""

    def __init__(self, package: Path = PACKAGE, modules: tuple[str, ...] = SECOND) -> None:
        self.package, self.modules = package, modules
        self.folder = Path(tempfile.mkdtemp(prefix="sprayarm-compile-"))
        env = dict(os.environ, NUMBA_CACHE_DIR=str(self.folder))
        self.process = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(PACKAGE / "_warmup.py"), str(package), *modules],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            text=True,
        )
        self.done: set[str] = set()
        self.names: list[str] = []  # the kernels it compiled, as far as this process knows
        self.counted = 0  # of which this process's _warmup counts so many
        self.lock = threading.Lock()
        self.lines: queue.Queue[str] = queue.Queue()  # its output, '' at its end
        threading.Thread(target=self._pump, name="sprayarm-compile-beside", daemon=True).start()

    def _pump(self) -> None:
        stdout: IO[str] | None = self.process.stdout
        if stdout is not None:
            try:
                for line in stdout:
                    self.lines.put(line)
            except (OSError, ValueError):  # closed by close()
                pass
        self.lines.put("")

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> None:  # type: ignore[override]
        if fullname in self.modules:
            self.wait_for(fullname)  # then the regular finders import it (from the cache now)

    def wait_for(self, module: str) -> None:
        from sprayarm import _warmup

        with self.lock:
            _warmup.waiting(f"{module.removeprefix('sprayarm.')} (in a second process)")
            try:
                self.read(module)
                self.copy()
            finally:
                _warmup.waited(self.names[self.counted :])
                self.counted = len(self.names)
            if self.done.issuperset(self.modules) or self.process.poll() is not None:
                self.close()

    def read(self, module: str) -> None:
        """The second process's lines until `module` is done (or it ended: failed; or it
        printed nothing for SILENT_S: stopped, this process compiles what is missing)."""
        while module not in self.done:
            try:
                line = self.lines.get(timeout=SILENT_S)
            except queue.Empty:
                line = ""
                self.process.kill()
            if not line:  # ended: this process compiles what was not passed on
                self.process.wait()
                return
            try:
                name, names = json.loads(line)
            except ValueError:
                continue
            self.done.add(str(name))
            self.names = [str(n) for n in names]

    def copy(self) -> None:
        """The second process's cache files of functions that this process has not cached."""
        from numba.core import caching

        package = self.package
        for folder in [package, *(p for p in package.rglob("*") if p.is_dir() and p.name != "__pycache__")]:
            source = folder / "__init__.py"
            written = self.folder / caching._CacheLocator.get_suitable_cache_subpath(str(source))  # type: ignore[no-untyped-call]
            if not written.is_dir():
                continue
            target = _cache_dir(source)
            if target is None:
                continue
            for index in written.glob("*.nbi"):
                if (target / index.name).exists():
                    continue
                data = [p for p in written.glob(index.name[: -len(".nbi")] + ".*.nbc")]
                if not data:
                    continue  # its data not written yet
                for file in data:
                    shutil.copyfile(file, target / file.name)
                shutil.copyfile(index, target / index.name)

    def close(self) -> None:
        if self.process.poll() is None and self.process.stdout is not None:
            self.copy()  # what it finished: the next process need not compile it again
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()
        shutil.rmtree(self.folder, ignore_errors=True)


_STARTED: list[_Second] = []


def start() -> None:
    """On a first run (a SECOND module's kernels not in the cache), compile those in a
    second process while this one compiles the others. Idempotent; does nothing when
    the cache is warm or once the modules are imported."""
    if _STARTED or any(module in sys.modules for module in SECOND):
        return
    if os.environ.get("SPRAYARM_PARALLEL_COMPILE", "1") == "0" or not _cold():
        return
    second = _Second()
    _STARTED.append(second)
    sys.meta_path.insert(0, second)
    atexit.register(second.close)


start()  # at the first import (by `import sprayarm`, before its kernels)
