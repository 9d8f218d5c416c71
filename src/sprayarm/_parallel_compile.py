"""A first run compiles on two cores: some kernels in a second process.

Numba compiles one kernel after the other on one core. On a first run (the disk cache
empty) `start()` lets a second Python process compile the kernels of `SECOND` while
this one compiles the others. They are kernels of sprayarm._jit.njit_on_first_call,
which compile at their first call (or typing by another kernel), not at import: when
this process comes to one of them, the hook sprayarm._jit.BEFORE_COMPILE waits until
the second process has compiled it, copies the cache files it wrote, and Numba loads
the kernel from them in milliseconds. So the order of SECOND is the order in which this
process needs them, and this process compiles the chain that the fast loop's own
compile waits for (runtime.loop.run_loop, the longest of all) meanwhile. After those,
the second process compiles the kernels of `LATER` at the lowest priority: what other
commands need first (an offline run's settling, the batch deposition), so that their
first run finds them cached; this process never waits for those.

The second process writes to a cache folder of its own (NUMBA_CACHE_DIR, a temporary
folder): two processes writing one function's index file at the same time could lose
an entry or pair an index with another signature's data. Only the files of functions
that this process's cache does not hold yet are copied, each file under a temporary
name first and renamed (Numba never reads half a file), each index after its data (a
missing data file makes Numba compile again: never a wrong kernel). The second process
runs the kernel modules alone, without the package's `__init__` (which would compile
this process's share too). If it fails or is slow, nothing changes but the time: this
process compiles whatever was not copied. SPRAYARM_PARALLEL_COMPILE=0 in the environment
compiles everything in this process.
"""

from __future__ import annotations

import atexit
import contextlib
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

from sprayarm import _jit

# the kernels compiled in the second process, each a module (its kernels marked live)
# or module:kernel, in the order this process comes to them in `sprayarm demo` (a `run`
# needs them in the same order), each with a kernel whose cache index tells a warm
# cache. This process meanwhile compiles the Newton-Raphson kernel (the start pose) and
# the fast loop, which types the first four (the wall model in the live modes'
# reference, the null-space and limits methods in the controller step); the others are
# loaded before the paced loop (runtime.controller.LiveController.warm). Figures on the
# 2-core machine, CPU seconds: this process about 7 s and then run_loop about 20 s with
# what it types itself; the second one about 2 s of robot kernels it compiles again,
# then 2, 6, 10 (the limits QP) and about 10 s for the rest
SECOND: tuple[tuple[str, str], ...] = (
    ("sprayarm.tunnel.wall_model", "wall_model.surface_inline-"),
    ("sprayarm.resolve.kernels:nullspace_steps_kernel", "kernels.nullspace_steps_kernel-"),
    ("sprayarm.resolve.limits", "limits.limits_step_kernel-"),
    ("sprayarm.resolve._active_set", "_active_set._direction-"),
    ("sprayarm.tunnel._wall_kernels", "_wall_kernels.wall_cast_kernel-"),
    ("sprayarm.tunnel._ray_kernels", "_ray_kernels.cast_serial_kernel-"),
    ("sprayarm.spray.kernels", "kernels.deposit_step-"),
    ("sprayarm.spray._tree", "_tree._build_kernel-"),
)
# then, at the lowest priority, what other commands need first (an offline run's settle,
# the batch deposition of an area run); this process does not wait for them
LATER = ("sprayarm.resolve.settle:settle_kernel", "sprayarm.spray.kernels:deposit_series")
SILENT_S = 600.0  # [s] the longest wait for the second process's next kernel, then this one compiles
PACKAGE = Path(__file__).parent  # as this process imports the package (the cache files are per path)
# a kernel that this process compiles first: when its cache entry is missing, this is a
# first run (a fresh install, another Numba)
FIRST = ("sprayarm.resolve.kernels", "kernels.newton_kernel-")

# the second process: the package and its subpackages as bare namespaces (their
# __init__ files not run), then each module imported; a line for each: its name and the
# kernels compiled so far (sprayarm._warmup, loaded from its file, counts them there too)
CHILD = """
import importlib, importlib.util, json, os, sys, types
from pathlib import Path
root = Path(sys.argv[1])
for folder in [root, *sorted(p.parent for p in root.rglob("__init__.py") if p.parent != root)]:
    name = ".".join([root.name, *folder.relative_to(root).parts])
    module = types.ModuleType(name)
    module.__path__ = [str(folder)]
    sys.modules[name] = module
def load(name, file):
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
here = Path(sys.argv[2])
_warmup = load("sprayarm._warmup", here / "_warmup.py")
_jit = load("sprayarm._jit", here / "_jit.py")
later = False
for item in sys.argv[3:]:
    if item == "--later":
        later = True
        os.nice(19)
        continue
    module, _, kernel = item.partition(":")
    importlib.import_module(module)
    _jit.load(module, kernel or None)
    print(json.dumps([item, _warmup.compiled().names]), flush=True)
"""


def _source(module: str) -> Path:
    parts = module.partition(":")[0].split(".")[1:]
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
    """True on a first run: this process's first kernel and some SECOND ones not cached.
    (When only SECOND ones are missing, this process compiles them itself when it needs
    them: a process that started with a warm cache starts no second one.)"""
    if _cached(*FIRST) is not False:
        return False
    return any(_cached(item, probe) is False for item, probe in SECOND)


class _Second:
    """The second process, and the hook that waits for its kernels."""

    def __init__(
        self, package: Path = PACKAGE, items: tuple[str, ...] | None = None, later: tuple[str, ...] = LATER
    ) -> None:
        self.package = package
        self.items = tuple(item for item, _ in SECOND) if items is None else items
        self.folder = Path(tempfile.mkdtemp(prefix="sprayarm-compile-"))
        env = dict(os.environ, NUMBA_CACHE_DIR=str(self.folder))
        self.process = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(package), str(PACKAGE), *self.items, "--later", *later],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            text=True,
        )
        self.done: set[str] = set()
        self.names: list[str] = []  # the kernels it compiled, as far as this process knows
        self.counted = 0  # of which this process's _warmup counts so many
        self.ended = False  # its output read to the end (or it was stopped)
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
        self.process.wait()
        with self.lock:  # what it compiled last (LATER): the next command finds it cached
            if self.folder.is_dir():
                with contextlib.suppress(OSError):  # removed meanwhile by close()
                    self.copy()

    def before_compile(self, module: str, name: str) -> None:
        """sprayarm._jit.BEFORE_COMPILE: a kernel of njit_on_first_call is about to
        compile here; when it is one of the second process's, wait for it."""
        for item in (f"{module}:{name}", module):
            if item in self.items:
                self.wait_for(item)
                return

    def wait_for(self, item: str) -> None:
        """Until the second process has compiled `item` (or ended), then its cache files
        copied here."""
        from sprayarm import _warmup

        with self.lock:
            if item in self.done or self.ended:
                return
            _warmup.waiting(f"{item.removeprefix('sprayarm.')} (in a second process)")
            try:
                self.read(item)
                self.copy()
            finally:
                _warmup.waited(self.names[self.counted :])
                self.counted = len(self.names)

    def read(self, item: str) -> None:
        """The second process's lines until `item` is done (or it ended: failed; or it
        printed nothing for SILENT_S: stopped, this process compiles what is missing)."""
        while item not in self.done:
            try:
                line = self.lines.get(timeout=SILENT_S)
            except queue.Empty:
                line = ""
                self.process.kill()
            if not line:  # ended: this process compiles what was not passed on
                self.process.wait()
                self.ended = True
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
                for file in [*data, index]:  # the index last
                    part = target / f"{file.name}.{os.getpid()}.part"
                    shutil.copyfile(file, part)
                    os.replace(part, target / file.name)

    def close(self) -> None:
        """At this process's exit: what the second one finished copied, the rest left."""
        if self.before_compile in _jit.BEFORE_COMPILE:
            _jit.BEFORE_COMPILE.remove(self.before_compile)
        with self.lock:
            self.ended = True
            if self.folder.is_dir():
                self.copy()  # what it finished: the next process need not compile it again
            if self.process.poll() is None:
                self.process.kill()
            self.process.wait()
            if self.process.stdout is not None:
                self.process.stdout.close()
            shutil.rmtree(self.folder, ignore_errors=True)


_STARTED: list[_Second] = []


def start() -> None:
    """On a first run (SECOND's kernels not in the cache), compile those in a second
    process while this one compiles the others. Idempotent; does nothing when the cache
    is warm."""
    if _STARTED:
        return
    if os.environ.get("SPRAYARM_PARALLEL_COMPILE", "1") == "0" or not _cold():
        return
    second = _Second()
    _STARTED.append(second)
    _jit.BEFORE_COMPILE.append(second.before_compile)
    atexit.register(second.close)


start()  # at the first import (by `import sprayarm`, before its kernels)
