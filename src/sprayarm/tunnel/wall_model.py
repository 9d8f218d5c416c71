"""The wall as measured: a robust surface fit of scanned points over a selected area.

The wall is described in cylindrical coordinates about a reference axis parallel to the
tunnel (x of frame O, through y = centre_y, z = centre_z): at a station x and an angle
theta from the crown towards +y, the wall is at radius r(x, theta) from the axis,

    S(x, theta) = (x, centre_y + r sin theta, centre_z + r cos theta),

the convention of sim.trajectory.Wall. Any cross-section that is star-shaped about the
axis point (circular, horseshoe and the road-tunnel profiles, seen from above the road)
is such a function. The fit bins the points on a grid of stations and angles; per cell it
takes the median radius, drops points farther from it than the outlier distance, and
averages the rest. A cell with fewer than min_points inliers has no data: its radius is
NaN, and every query that needs it answers NaN ("unknown"), never 0 and never a guess.

Queries (compiled, for the automatic mode): the wall point and normal at (x, theta), the
radial closest point of a point, and the distance along a jet to the wall.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm._jit import njit_on_first_call
from sprayarm.errors import InputError
from sprayarm.robot.kernels import IN1, IN2

FloatArray = NDArray[np.float64]
#: The most cells a wall model accepts (4,000 m^2 of wall at 0.1 m cells).
MAX_CELLS = 400_000


@dataclass(frozen=True)
class WallGrid:
    """The selected area and its cells: stations [m] and angles [rad] (cell edges from
    the first to the last value), the reference axis height and offset [m]."""

    station_from_m: float
    station_to_m: float
    station_cells: int
    angle_from_rad: float
    angle_to_rad: float
    angle_cells: int
    centre_y_m: float = 0.0
    centre_z_m: float = 2.2

    def __post_init__(self) -> None:
        values = (self.station_from_m, self.station_to_m, self.angle_from_rad, self.angle_to_rad)
        if not all(math.isfinite(v) for v in (*values, self.centre_y_m, self.centre_z_m)):
            raise InputError(f"WallGrid: {self!r} holds a value that is not finite")
        if not self.station_from_m < self.station_to_m:
            raise InputError(
                f"station_from_m {self.station_from_m} must be less than station_to_m {self.station_to_m}"
            )
        if (
            not self.angle_from_rad < self.angle_to_rad
            or self.angle_to_rad - self.angle_from_rad > 2 * math.pi
        ):
            raise InputError(
                f"angles {self.angle_from_rad}..{self.angle_to_rad} rad: from < to, spanning at most 2 pi"
            )
        for name, count in (("station_cells", self.station_cells), ("angle_cells", self.angle_cells)):
            if not (isinstance(count, int) and 1 <= count <= 100_000):
                raise InputError(f"{name}: {count!r}; valid: a whole number from 1 to 100000")
        if self.station_cells * self.angle_cells > MAX_CELLS:
            raise InputError(
                f"{self.station_cells} x {self.angle_cells} cells; at most {MAX_CELLS} are accepted"
                " (larger cells, or a smaller area)"
            )

    def cell_centres(self) -> tuple[FloatArray, FloatArray]:
        """The stations (station_cells,) [m] and angles (angle_cells,) [rad] of the cells' centres."""
        station_step = (self.station_to_m - self.station_from_m) / self.station_cells
        angle_step = (self.angle_to_rad - self.angle_from_rad) / self.angle_cells
        stations = self.station_from_m + (np.arange(self.station_cells) + 0.5) * station_step
        angles = self.angle_from_rad + (np.arange(self.angle_cells) + 0.5) * angle_step
        return np.asarray(stations, dtype=np.float64), np.asarray(angles, dtype=np.float64)

    def packed(self) -> FloatArray:
        return np.array(
            [
                self.station_from_m,
                (self.station_to_m - self.station_from_m) / self.station_cells,
                self.station_cells,
                self.angle_from_rad,
                (self.angle_to_rad - self.angle_from_rad) / self.angle_cells,
                self.angle_cells,
                self.centre_y_m,
                self.centre_z_m,
            ]
        )


class JetHit(NamedTuple):
    """Where a jet meets the measured wall; NaN entries when unknown or missed."""

    distance_m: float  # along the jet from the nozzle
    point: FloatArray  # (3,) in O
    normal: FloatArray  # (3,) unit, pointing into the tunnel
    incidence_rad: float  # angle between the jet and the wall normal (0: square on)


# -- compiled queries -------------------------------------------------------------------

TRIPLE = nb.types.UniTuple(nb.float64, 3)  # type: ignore[no-untyped-call]


@nb.njit(inline="always", cache=True)
def _cylindrical(grid, x, y, z):  # type: ignore[no-untyped-def]
    dy, dz = y - grid[6], z - grid[7]
    return x, math.atan2(dy, dz), math.sqrt(dy * dy + dz * dz)


# _radius, surface_inline and _jet are called, not inlined into their callers' Numba IR:
# _radius sits five times in surface_inline, which sits in _jet and in the automatic
# mode of the control loop, and inlining that IR at every call site made most of the
# compile time of a first run; LLVM still inlines the compiled code where it pays. Their
# explicit signatures (the grid read-only) serve writable grids as well: one compile each.
@njit_on_first_call(TRIPLE(IN2, IN1, nb.float64, nb.float64), live=True)
def _radius(radii, grid, station, angle):  # type: ignore[no-untyped-def]
    """Bilinear r(x, theta) between cell centres; NaN outside the area or next to a cell
    without data. Returns (r, dr/dx, dr/dtheta)."""
    nan = math.nan
    u = (station - grid[0]) / grid[1] - 0.5
    v = (angle - grid[3]) / grid[4] - 0.5
    nx, na = int(grid[2]), int(grid[5])
    if not (-0.5 <= u <= nx - 0.5 and -0.5 <= v <= na - 0.5):
        return nan, nan, nan
    i = min(max(math.floor(u), 0), max(nx - 2, 0))
    j = min(max(math.floor(v), 0), max(na - 2, 0))
    i1, j1 = min(i + 1, nx - 1), min(j + 1, na - 1)
    fu = min(max(u - i, 0.0), 1.0) if nx > 1 else 0.0
    fv = min(max(v - j, 0.0), 1.0) if na > 1 else 0.0
    r00, r01, r10, r11 = radii[i, j], radii[i, j1], radii[i1, j], radii[i1, j1]
    r = (1 - fu) * ((1 - fv) * r00 + fv * r01) + fu * ((1 - fv) * r10 + fv * r11)
    drdu = (1 - fv) * (r10 - r00) + fv * (r11 - r01) if nx > 1 else 0.0
    drdv = (1 - fu) * (r01 - r00) + fu * (r11 - r10) if na > 1 else 0.0
    return r, drdu / grid[1], drdv / grid[4]


@njit_on_first_call(nb.boolean(IN2, IN1, nb.float64, nb.float64, nb.float64[::1], nb.float64[::1]), live=True)
def surface_inline(radii, grid, station, angle, point, normal):  # type: ignore[no-untyped-def]
    """Wall point and inward unit normal at (x, theta); False when unknown. The slopes
    are central differences over one cell each way, so that the normal, like the point,
    is continuous across cell edges (the bilinear slopes jump there); next to a cell
    without data the bilinear slopes are used."""
    r, drdx, drdt = _radius(radii, grid, station, angle)
    if not math.isfinite(r):
        return False
    hx, ht = grid[1], grid[4]
    ahead, _, _ = _radius(radii, grid, station + hx, angle)
    behind, _, _ = _radius(radii, grid, station - hx, angle)
    if math.isfinite(ahead) and math.isfinite(behind):
        drdx = (ahead - behind) / (2.0 * hx)
    left, _, _ = _radius(radii, grid, station, angle + ht)
    right, _, _ = _radius(radii, grid, station, angle - ht)
    if math.isfinite(left) and math.isfinite(right):
        drdt = (left - right) / (2.0 * ht)
    s, c = math.sin(angle), math.cos(angle)
    point[0], point[1], point[2] = station, grid[6] + r * s, grid[7] + r * c
    # dS/dx = (1, drdx s, drdx c), dS/dtheta = (0, drdt s + r c, drdt c - r s)
    ax, ay, az = 1.0, drdx * s, drdx * c
    bx, by, bz = 0.0, drdt * s + r * c, drdt * c - r * s
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if ny * s + nz * c > 0.0:  # make it point towards the axis, into the tunnel
        norm = -norm
    normal[0], normal[1], normal[2] = nx / norm, ny / norm, nz / norm
    return True


@njit_on_first_call(nb.boolean(IN2, IN1, nb.float64, nb.float64, nb.float64[::1], nb.float64[::1]), live=True)
def surface_kernel(radii, grid, station, angle, point, normal):  # type: ignore[no-untyped-def]
    """Entry point of surface_inline."""
    return surface_inline(radii, grid, station, angle, point, normal)


@njit_on_first_call(nb.boolean[::1](IN2, IN1, IN1, IN1, nb.float64[:, ::1], nb.float64[:, ::1]), live=True)
def surfaces_kernel(radii, grid, stations, angles, points, normals):  # type: ignore[no-untyped-def]
    """surface_inline at every (stations[k], angles[k]); rows left NaN where unknown."""
    count = stations.shape[0]
    known = np.zeros(count, dtype=np.bool_)
    point, normal = np.empty(3), np.empty(3)
    for k in range(count):
        if surface_inline(radii, grid, stations[k], angles[k], point, normal):
            known[k] = True
            for r in range(3):
                points[k, r], normals[k, r] = point[r], normal[r]
        else:
            for r in range(3):
                points[k, r], normals[k, r] = math.nan, math.nan
    return known


@nb.njit(inline="always", cache=True)
def _gap(radii, grid, origin, direction, t):  # type: ignore[no-untyped-def]
    """Radial distance of the jet point at t minus the wall radius there (NaN: unknown)."""
    x = origin[0] + t * direction[0]
    y = origin[1] + t * direction[1]
    z = origin[2] + t * direction[2]
    station, angle, rho = _cylindrical(grid, x, y, z)
    r, _, _ = _radius(radii, grid, station, angle)
    return rho - r


@nb.njit(cache=True)
def _jet(radii, grid, origin, direction, max_range, point, normal):  # type: ignore[no-untyped-def]
    """Distance along the jet `direction` (normalised here) from `origin` to the wall:
    the first t where the radial distance reaches r(x, theta); NaN when unknown (a cell
    without data on the way) or missed. Marches in steps of half the smaller cell size
    to bracket the crossing, then refines it by regula falsi (Illinois) to 1e-7 m."""
    length = math.sqrt(direction[0] ** 2 + direction[1] ** 2 + direction[2] ** 2)
    if not length > 0.0:
        return math.nan
    d = np.empty(3)
    for r in range(3):
        d[r] = direction[r] / length
    radius_scale = grid[7]  # a typical radius, for the angular cell size in metres
    step = 0.5 * min(grid[1], abs(grid[4]) * max(radius_scale, 1.0))
    step = max(step, 0.005)
    low = 0.0
    g_low = _gap(radii, grid, origin, d, low)
    if not (g_low < 0.0):  # unknown, or the nozzle is not inside the measured wall
        return math.nan
    t_hit = math.nan
    while low < max_range:
        high = min(low + step, max_range)
        g_high = _gap(radii, grid, origin, d, high)
        if not math.isfinite(g_high):
            return math.nan  # a cell without data before the wall: unknown
        if g_high >= 0.0:
            side = 0
            for _ in range(60):  # Illinois regula falsi on [low, high]
                t = (low * g_high - high * g_low) / (g_high - g_low)
                g = _gap(radii, grid, origin, d, t)
                if not math.isfinite(g):
                    return math.nan
                if g >= 0.0:
                    high, g_high = t, g
                    if side == 1:
                        g_low *= 0.5
                    side = 1
                else:
                    low, g_low = t, g
                    if side == -1:
                        g_high *= 0.5
                    side = -1
                if high - low < 1e-7 or abs(g) < 1e-10:
                    break
            t_hit = t
            break
        low, g_low = high, g_high
    if not math.isfinite(t_hit):
        return math.nan
    station, angle, _ = _cylindrical(
        grid, origin[0] + t_hit * d[0], origin[1] + t_hit * d[1], origin[2] + t_hit * d[2]
    )
    if not surface_inline(radii, grid, station, angle, point, normal):
        return math.nan
    return t_hit


@njit_on_first_call(nb.float64(IN2, IN1, IN1, IN1, nb.float64, nb.float64[::1], nb.float64[::1]))
def jet_kernel(radii, grid, origin, direction, max_range, point, normal):  # type: ignore[no-untyped-def]
    """Entry point of _jet."""
    return _jet(radii, grid, origin, direction, max_range, point, normal)


JET_BAD_ORIGIN = 1
JET_BAD_DIRECTION = 2
JET_ZERO_DIRECTION = 3


@njit_on_first_call(nb.int64(IN2, IN1, IN1, IN1, nb.float64, nb.float64[::1]), live=True)
def jet_query_kernel(radii, grid, origin, direction, max_range, out):  # type: ignore[no-untyped-def]
    """WallModel.jet in one call: checks the inputs (a JET_* status, 0 when good), then
    out = [distance, point (3), normal (3), incidence], NaN when unknown or missed."""
    for r in range(3):
        if not abs(origin[r]) <= 1e9:
            return JET_BAD_ORIGIN
        if not abs(direction[r]) <= 1e9:
            return JET_BAD_DIRECTION
    norm = math.sqrt(direction[0] ** 2 + direction[1] ** 2 + direction[2] ** 2)
    if norm < 1e-12:
        return JET_ZERO_DIRECTION
    point, normal = out[1:4], out[4:7]
    t = _jet(radii, grid, origin, direction, max_range, point, normal)
    if not math.isfinite(t):
        for r in range(8):
            out[r] = math.nan
        return 0
    cosine = -(direction[0] * normal[0] + direction[1] * normal[1] + direction[2] * normal[2]) / norm
    out[0] = t
    out[7] = math.acos(min(1.0, max(-1.0, cosine)))
    return 0


# -- the model --------------------------------------------------------------------------


def _vector3(value: Any) -> FloatArray | None:
    """value itself when it is a C-contiguous float64 array of shape (3,) (the kernel
    checks its entries), else None (the slow path converts it or says what is wrong)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (3,):
        return value if value.flags.c_contiguous else None
    return None


@dataclass(frozen=True, eq=False)
class WallModel:
    """A fitted wall: radius per cell (NaN: no data), inlier counts, the grid."""

    grid: WallGrid
    radius_m: FloatArray  # (station_cells, angle_cells)
    counts: NDArray[np.int64]  # inliers per cell
    rms_m: FloatArray  # rms residual of the inliers per cell (NaN: no data)

    def __post_init__(self) -> None:
        if not isinstance(self.grid, WallGrid):
            raise InputError(f"grid: {type(self.grid).__name__} is not a WallGrid")
        shape = (self.grid.station_cells, self.grid.angle_cells)
        for name in ("radius_m", "counts", "rms_m"):
            value = np.asarray(getattr(self, name))
            if value.shape != shape:
                raise InputError(f"{name}: shape {value.shape}; the grid has {shape} cells")
        radius = np.asarray(self.radius_m)
        if radius.dtype != np.float64 or not radius.flags.c_contiguous:
            radius = np.ascontiguousarray(radius, dtype=np.float64)
            object.__setattr__(self, "radius_m", radius)
        known = radius[np.isfinite(radius)]
        if known.size and not (known > 0.0).all():
            raise InputError("radius_m: a cell with data has a radius <= 0; the wall lies around the axis")
        if np.isinf(radius).any():
            raise InputError("radius_m: infinite entries; a cell without data is NaN")

    @property
    def coverage(self) -> NDArray[np.bool_]:
        """True for the cells with data, shape (station_cells, angle_cells)."""
        return np.asarray(np.isfinite(self.radius_m))

    @property
    def covered_fraction(self) -> float:
        return float(self.coverage.mean())

    def surface(self, station_m: float, angle_rad: float) -> tuple[FloatArray, FloatArray] | None:
        """(wall point (3,), inward normal (3,)) at a station and angle, None if unknown."""
        point, normal = np.empty(3), np.empty(3)
        ok = surface_kernel(
            self.radius_m, self.packed_grid, float(station_m), float(angle_rad), point, normal
        )
        return (point, normal) if ok else None

    def surfaces(self, stations_m: Any, angles_rad: Any) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """`surface` at many places: (points (N, 3), normals (N, 3), known (N,)); the rows
        of unknown places hold NaN."""
        stations = _validate.vector("stations_m", stations_m, np.size(stations_m))
        angles = _validate.vector("angles_rad", angles_rad, len(stations), what="one angle per station")
        points, normals = np.empty((len(stations), 3)), np.empty((len(stations), 3))
        known = surfaces_kernel(self.radius_m, self.packed_grid, stations, angles, points, normals)
        return points, normals, known

    def closest_point(self, point: Any) -> tuple[FloatArray, FloatArray] | None:
        """The wall point radially outward of `point` (3,) and its normal (the closest
        point for a wall without steep slopes), None if unknown."""
        p = _validate.vector("point", point, 3)
        angle = math.atan2(p[1] - self.grid.centre_y_m, p[2] - self.grid.centre_z_m)
        return self.surface(p[0], angle)

    def jet(self, origin: Any, direction: Any, *, max_range_m: float = 20.0) -> JetHit:
        """Where the jet from `origin` (3,) along `direction` (3,) meets the wall."""
        if not (isinstance(max_range_m, (int, float)) and 0.0 < max_range_m < math.inf):
            raise InputError(f"max_range_m: {max_range_m!r}; valid: a finite distance > 0 [m]")
        o = _vector3(origin)
        o = o if o is not None else _validate.vector("origin", origin, 3)
        d = _vector3(direction)
        d = d if d is not None else _validate.vector("direction", direction, 3)
        out = np.empty(8)
        status = jet_query_kernel(self.radius_m, self.packed_grid, o, d, float(max_range_m), out)
        if status == JET_BAD_ORIGIN:
            _validate.vector("origin", o, 3)  # raises, naming the entries
        if status == JET_BAD_DIRECTION:
            _validate.vector("direction", d, 3)
        if status != 0:
            raise InputError("direction: the zero vector is not a jet direction")
        return JetHit(float(out[0]), out[1:4], out[4:7], float(out[7]))

    @functools.cached_property
    def packed_grid(self) -> FloatArray:
        return self.grid.packed()


def fit_wall(points: Any, grid: WallGrid, *, min_points: int = 3, outlier_m: float = 0.05) -> WallModel:
    """Fit the wall of `grid` to scanned points (N, 3) in frame O. Points with a
    non-finite coordinate are invalid returns and are ignored (counted by the scanner),
    points outside the area are ignored. outlier_m: points farther than this from their
    cell's median radius are dropped (dust, the boom itself)."""
    raw = np.asarray(points, dtype=np.float64)
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise InputError(f"points: shape {raw.shape} is not valid; expected (N, 3) in frame O [m]")
    if not (isinstance(min_points, int) and min_points >= 1):
        raise InputError(f"min_points: {min_points!r}; valid: a whole number >= 1")
    if not (math.isfinite(outlier_m) and outlier_m > 0):
        raise InputError(f"outlier_m: {outlier_m!r} must be a positive distance [m]")
    good = np.isfinite(raw).all(axis=1)
    pts = raw[good]
    dy, dz = pts[:, 1] - grid.centre_y_m, pts[:, 2] - grid.centre_z_m
    angle = np.arctan2(dy, dz)
    radius = np.hypot(dy, dz)
    i = np.floor(
        (pts[:, 0] - grid.station_from_m) / (grid.station_to_m - grid.station_from_m) * grid.station_cells
    )
    j = np.floor((angle - grid.angle_from_rad) / (grid.angle_to_rad - grid.angle_from_rad) * grid.angle_cells)
    inside = (i >= 0) & (i < grid.station_cells) & (j >= 0) & (j < grid.angle_cells)
    cells = grid.station_cells * grid.angle_cells
    cell = (i[inside] * grid.angle_cells + j[inside]).astype(np.int64)
    r = radius[inside]
    medians = np.full(cells, np.nan)
    if len(cell):
        order = np.lexsort((r, cell))
        cell_sorted, r_sorted = cell[order], r[order]
        starts = np.flatnonzero(np.r_[True, cell_sorted[1:] != cell_sorted[:-1]])
        sizes = np.diff(np.r_[starts, len(cell_sorted)])
        owners = cell_sorted[starts]
        lower = r_sorted[starts + (sizes - 1) // 2]
        upper = r_sorted[starts + sizes // 2]
        medians[owners] = 0.5 * (lower + upper)
    inlier = np.abs(r - medians[cell]) <= outlier_m if len(cell) else np.zeros(0, dtype=bool)
    counts = np.bincount(cell[inlier], minlength=cells)
    sums = np.bincount(cell[inlier], weights=r[inlier], minlength=cells)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums / counts
        squares = np.bincount(cell[inlier], weights=r[inlier] ** 2, minlength=cells)
        rms = np.sqrt(np.maximum(squares / counts - mean**2, 0.0))
    known = counts >= min_points
    mean[~known] = np.nan
    rms[~known] = np.nan
    shape = (grid.station_cells, grid.angle_cells)
    radius_m = np.ascontiguousarray(mean.reshape(shape))
    radius_m.setflags(write=False)
    return WallModel(grid=grid, radius_m=radius_m, counts=counts.reshape(shape), rms_m=rms.reshape(shape))
