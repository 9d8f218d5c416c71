"""The tunnel: cross-section profiles, the rough rock wall (analytic and as a mesh), the
simulated laser scanner and the measuring process that turns scans into a point cloud in
frame O (x along the tunnel axis, y left, z up, the road at z = 0)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sprayarm.tunnel.measuring import (
        INVALID,
        MISSING,
        TOO_CLOSE,
        VALID,
        ScanCloud,
        classify,
        measure,
        scan_cloud,
    )
    from sprayarm.tunnel.mesh import (
        WallMesh,
    )
    from sprayarm.tunnel.profile import (
        T_PROFILES,
        Profile,
        Segment,
        TProfileRow,
        circular_profile,
        horseshoe_profile,
        t_profile,
        two_radius_profile,
    )
    from sprayarm.tunnel.profile_file import (
        load_profile_csv,
    )
    from sprayarm.tunnel.raycast import (
        MeshIndex,
        RayHits,
    )
    from sprayarm.tunnel.roughness import (
        SMOOTH,
        Roughness,
    )
    from sprayarm.tunnel.scanner import (
        LaserScanner,
        Scan,
        ScannerMount,
        ScannerSpec,
        scanner_from_mapping,
    )
    from sprayarm.tunnel.wall import (
        Alignment,
        RockWall,
        WallHits,
    )

# public name -> module; imported on first use, so that importing one submodule (e.g.
# sprayarm.tunnel.wall_model) does not load the ray-casting kernels
_EXPORTS = {
    "Alignment": "sprayarm.tunnel.wall",
    "INVALID": "sprayarm.tunnel.measuring",
    "LaserScanner": "sprayarm.tunnel.scanner",
    "MISSING": "sprayarm.tunnel.measuring",
    "MeshIndex": "sprayarm.tunnel.raycast",
    "ScanCloud": "sprayarm.tunnel.measuring",
    "Profile": "sprayarm.tunnel.profile",
    "RayHits": "sprayarm.tunnel.raycast",
    "RockWall": "sprayarm.tunnel.wall",
    "Roughness": "sprayarm.tunnel.roughness",
    "SMOOTH": "sprayarm.tunnel.roughness",
    "Scan": "sprayarm.tunnel.scanner",
    "ScannerMount": "sprayarm.tunnel.scanner",
    "ScannerSpec": "sprayarm.tunnel.scanner",
    "Segment": "sprayarm.tunnel.profile",
    "TOO_CLOSE": "sprayarm.tunnel.measuring",
    "TProfileRow": "sprayarm.tunnel.profile",
    "T_PROFILES": "sprayarm.tunnel.profile",
    "VALID": "sprayarm.tunnel.measuring",
    "WallHits": "sprayarm.tunnel.wall",
    "WallMesh": "sprayarm.tunnel.mesh",
    "circular_profile": "sprayarm.tunnel.profile",
    "classify": "sprayarm.tunnel.measuring",
    "horseshoe_profile": "sprayarm.tunnel.profile",
    "load_profile_csv": "sprayarm.tunnel.profile_file",
    "measure": "sprayarm.tunnel.measuring",
    "scan_cloud": "sprayarm.tunnel.measuring",
    "scanner_from_mapping": "sprayarm.tunnel.scanner",
    "t_profile": "sprayarm.tunnel.profile",
    "two_radius_profile": "sprayarm.tunnel.profile",
}

__all__ = [
    "INVALID",
    "MISSING",
    "SMOOTH",
    "TOO_CLOSE",
    "T_PROFILES",
    "VALID",
    "Alignment",
    "LaserScanner",
    "MeshIndex",
    "Profile",
    "RayHits",
    "RockWall",
    "Roughness",
    "Scan",
    "ScanCloud",
    "ScannerMount",
    "ScannerSpec",
    "Segment",
    "TProfileRow",
    "WallHits",
    "WallMesh",
    "circular_profile",
    "classify",
    "horseshoe_profile",
    "load_profile_csv",
    "measure",
    "scan_cloud",
    "scanner_from_mapping",
    "t_profile",
    "two_radius_profile",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
