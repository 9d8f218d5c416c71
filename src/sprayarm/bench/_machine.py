"""What the benchmarks ran on: CPU, cores and library versions."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ("unknown" elsewhere)."""
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return platform.processor() or "unknown"
    for line in text.splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def _version(distribution: str) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "not installed"


def load_average() -> str:
    """The 1, 5 and 15 minute load averages ("unknown" where the OS has none)."""
    try:
        return ", ".join(f"{value:.2f}" for value in os.getloadavg())
    except (AttributeError, OSError):
        return "unknown"


def _git(where: Path, *args: str) -> str:
    done = subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True, check=True)
    return done.stdout.strip()


def source_revision() -> str:
    """The git commit of the sprayarm source (and whether src/ has local changes), or
    "not a git checkout"."""
    here = Path(__file__).resolve().parent
    try:
        head = _git(here, "rev-parse", "--short", "HEAD")
        changes = _git(here, "status", "--porcelain", "--", str(here.parent))
    except (OSError, subprocess.CalledProcessError):
        return "not a git checkout"
    return f"git {head}" + (" + uncommitted changes in src/sprayarm" if changes else "")


def describe() -> dict[str, str]:
    """Machine and software of this run, as printable strings."""
    import numba

    cores = os.cpu_count() or 0
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cores
    from sprayarm import __version__

    return {
        "sprayarm": f"{__version__} ({source_revision()})",
        "cpu": cpu_model(),
        "cores": f"{cores} logical, {usable} usable by this process, {numba.get_num_threads()} Numba threads",
        "os": platform.platform(),
        "python": f"{platform.python_implementation()} {sys.version.split()[0]} ({sys.executable})",
        "numpy": _version("numpy"),
        "numba": _version("numba"),
        "pinocchio": _version("pin"),
        "roboticstoolbox": _version("roboticstoolbox-python"),
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE", "not set"),
        "load at start": load_average() + " (1, 5, 15 min)",
    }


def peak_mb() -> float:
    """This process image's peak resident memory [MB] (VmHWM). getrusage's ru_maxrss
    would include the parent's size at the fork, which Linux keeps across exec."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
