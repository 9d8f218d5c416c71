"""The Robot: an immutable description of the arm with its kinematics.

`load_robot()` returns the reference robot sc30; `load_robot(path)` loads a parameter file
(`*.yaml`), a directory holding one, or a bare URDF (any serial chain of revolute and
prismatic joints; unit weights and no constraints then).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from sprayarm import _validate
from sprayarm._memo import Memo
from sprayarm.errors import DescriptionError, InputError
from sprayarm.robot import kernels, reference
from sprayarm.robot.description import (
    FORMAT,
    NozzleCircling,
    Redundancy,
    default_redundancy,
    parse_redundancy,
    read_parameter_file,
)
from sprayarm.robot.urdf import PRISMATIC, Chain, load_chain

FloatArray = NDArray[np.float64]

_NDARRAY = np.ndarray  # the kernels' fast path takes plain arrays only

#: The robots loaded in this process, by their file (kept while their files are unchanged).
_ROBOTS: Memo[Robot] = Memo()

#: |cos(beta)| below this counts as near the beta = +-90 deg singularity (about 2.6 deg).
NEAR_SINGULAR_COS_BETA = 0.045


def _readonly(array: NDArray[Any]) -> NDArray[Any]:
    array = np.array(array)
    array.setflags(write=False)
    return array


_PACKAGE = Path(__file__).resolve().parent.parent  # src/sprayarm or the installed package


def descriptions_dir() -> Path:
    """Where the shipped robot descriptions are: inside the installed package, or the
    repository's descriptions/ folder for an editable install."""
    here = _PACKAGE
    for candidate in (here / "descriptions", here.parent.parent / "descriptions"):
        if (candidate / "sc30" / "sc30.yaml").is_file():
            return candidate
    raise DescriptionError(here, "descriptions", "the shipped robot descriptions are missing")


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial arm: kinematic chain, limits and redundancy parameters (SI units).

    Joints are the kinematic joints q1..qn in chain order; the nozzle circling joint
    (paper joint 9) is not among them (see `circling`).
    """

    name: str
    chain: Chain
    tip: FloatArray = field(repr=False)  # (4, 4) tip pose after the last joint
    redundancy: Redundancy = field(repr=False)
    circling: NozzleCircling | None
    urdf_path: Path
    parameter_path: Path | None
    packed: FloatArray = field(repr=False)  # chain packed for the kernels
    # objects derived from this robot by other layers (e.g. the default solver of
    # solve_constrained), kept with it; not part of the description
    derived: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_joints(self) -> int:
        """Number of kinematic joints n (8 for the sc30)."""
        return len(self.chain.joint_names)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """URDF names of the kinematic joints, q1..qn."""
        return self.chain.joint_names

    @property
    def lower(self) -> FloatArray:
        """Lower position limits [rad] or [m], shape (n,)."""
        return self.chain.lower

    @property
    def upper(self) -> FloatArray:
        """Upper position limits [rad] or [m], shape (n,)."""
        return self.chain.upper

    @property
    def velocity_limits(self) -> FloatArray:
        """Velocity limits [rad/s] or [m/s], shape (n,)."""
        return self.chain.velocity_limits

    @property
    def prismatic(self) -> NDArray[np.bool_]:
        """True for prismatic joints, shape (n,)."""
        return np.asarray(self.chain.joint_types == PRISMATIC)

    # -- kinematics ------------------------------------------------------------------------

    def _q(self, q: Any) -> FloatArray:
        return _validate.vector("q", q, self.n_joints, what=f"joint values of {self.joint_names}")

    def _fail(self, status: int, q: Any) -> None:
        self._q(q)  # raises the precise message
        raise InputError(f"q: rejected (status {status})")  # pragma: no cover

    def forward(self, q: Any) -> FloatArray:
        """Pose T_O_tcp of the nozzle tip in frame O, shape (4, 4)."""
        pose = np.empty((4, 4))
        if type(q) is not _NDARRAY:  # lists, masked arrays, ...: checked and converted first
            q = self._q(q)
        try:
            status = kernels.forward_kernel(q, self.packed, pose)
        except TypeError:
            status = kernels.forward_kernel(self._q(q), self.packed, pose)
        if status:
            self._fail(status, q)
        return pose

    def task(self, q: Any) -> FloatArray:
        """Task coordinates x = [x, y, z, alpha, beta] [m, rad] (paper eq. 2), shape (5,)."""
        return self.task_and_jacobian(q)[0]

    def task_jacobian(self, q: Any) -> FloatArray:
        """Analytic Jacobian dx/dq of the task coordinates, shape (5, n).

        The angle rows are undefined at beta = +-90 deg (see `near_singular`)."""
        return self.task_and_jacobian(q)[1]

    def task_and_jacobian(self, q: Any) -> tuple[FloatArray, FloatArray]:
        """(task (5,), task Jacobian (5, n)) in one pass."""
        x = np.empty(5)
        jac = np.empty((5, self.n_joints))
        if type(q) is not _NDARRAY:
            q = self._q(q)
        try:
            status = kernels.task_kernel(q, self.packed, x, jac)
        except TypeError:
            status = kernels.task_kernel(self._q(q), self.packed, x, jac)
        if status:
            self._fail(status, q)
        return x, jac

    def geometric_jacobian(self, q: Any) -> FloatArray:
        """Geometric Jacobian of the nozzle tip, shape (6, n): rows [v; omega], both in
        frame O, v the velocity of the tip point (Pinocchio's LOCAL_WORLD_ALIGNED)."""
        jac = np.empty((6, self.n_joints))
        if type(q) is not _NDARRAY:
            q = self._q(q)
        try:
            status = kernels.geometric_jacobian_kernel(q, self.packed, jac)
        except TypeError:
            status = kernels.geometric_jacobian_kernel(self._q(q), self.packed, jac)
        if status:
            self._fail(status, q)
        return jac

    def task_batch(self, qs: Any) -> tuple[FloatArray, FloatArray]:
        """Task coordinates (B, 5) and task Jacobians (B, 5, n) of B configurations (B, n),
        computed in parallel."""
        qs = _validate.matrix_rows("qs", qs, self.n_joints)
        xs = np.empty((qs.shape[0], 5))
        jacs = np.empty((qs.shape[0], 5, self.n_joints))
        kernels.task_batch_kernel(qs, self.packed, xs, jacs, max(1, min(numba.get_num_threads(), len(qs))))
        return xs, jacs

    def near_singular(self, x: Any) -> bool:
        """True when a task pose has its jet within about 2.6 deg of the tunnel axis
        (beta near +-90 deg), where alpha is undefined."""
        x = _validate.vector("x", x, 5, what="[x, y, z, alpha, beta]")
        return bool(abs(np.cos(x[4])) < NEAR_SINGULAR_COS_BETA)

    def within_limits(self, q: Any, *, margin: float = 0.0) -> NDArray[np.bool_]:
        """Per joint: lower + margin <= q <= upper - margin, shape (n,).

        margin: a finite number [rad] or [m] (negative: a tolerance beyond the limits)."""
        q = self._q(q)
        margin = _validate.real_number("margin", margin, unit="rad or m")
        return np.asarray((q >= self.lower + margin) & (q <= self.upper - margin))

    def violated_limits(self, q: Any) -> tuple[str, ...]:
        """Names of the joints outside their position limits."""
        inside = self.within_limits(q)
        return tuple(name for name, ok in zip(self.joint_names, inside, strict=True) if not ok)

    # -- the NumPy reference of the same kinematics, for tests --------------------------

    def reference_forward(self, q: Any) -> FloatArray:
        """NumPy reference of `forward`."""
        return reference.joint_frames(
            self._q(q), self.chain.origins, self.chain.axes, self.chain.joint_types, self.tip
        )[0]

    def reference_geometric_jacobian(self, q: Any) -> FloatArray:
        """NumPy reference of `geometric_jacobian`."""
        return reference.geometric_jacobian(
            self._q(q), self.chain.origins, self.chain.axes, self.chain.joint_types, self.tip
        )

    def reference_task_jacobian(self, q: Any) -> FloatArray:
        """NumPy reference of `task_jacobian`."""
        q = self._q(q)
        pose = self.reference_forward(q)
        return reference.task_jacobian_from_geometric(pose, self.reference_geometric_jacobian(q))


def _from_chain(
    chain_file: Path,
    *,
    name: str | None,
    base_link: str | None,
    tip_link: str | None,
    circling: NozzleCircling | None,
    parameter_path: Path | None,
    raw_redundancy: Any,
) -> Robot:
    exclude = (circling.joint,) if circling else ()
    chain = load_chain(chain_file, base_link=base_link, tip_link=tip_link, exclude=exclude)
    tip = chain.tip
    if raw_redundancy is None or parameter_path is None:
        redundancy = default_redundancy(len(chain.joint_names))
    else:
        redundancy = parse_redundancy(parameter_path, raw_redundancy, chain.joint_names)
    return Robot(
        name=name or chain.robot_name,
        chain=chain,
        tip=_readonly(tip),
        redundancy=redundancy,
        circling=circling,
        urdf_path=chain_file,
        parameter_path=parameter_path,
        packed=_readonly(kernels.pack_chain(chain.origins, chain.axes, chain.joint_types, tip)),
    )


def load_robot(path: str | Path | None = None) -> Robot:
    """Load a robot description; the reference robot sc30 when no path is given.

    path: a parameter file (`.yaml`), a directory holding one, or a URDF (`.urdf`).
    Raises DescriptionError naming the file, element and value of any problem, and
    InputError for a path that is not a str or os.PathLike.
    """
    path = descriptions_dir() / "sc30" / "sc30.yaml" if path is None else _validate.check_path(path)
    try:
        is_directory = path.is_dir()
    except OSError as err:
        raise DescriptionError(path, "file", f"cannot be read ({err.strerror or err})") from None
    if is_directory:
        found = [f for f in sorted(path.glob("*.yaml")) if _is_description(f)]
        if len(found) != 1:
            raise DescriptionError(
                path,
                "directory",
                f"expected one *.yaml parameter file (format: {FORMAT}), found {len(found)}",
            )
        path = found[0]
    # by the path as given from this directory: the robot names its files that way
    return _ROBOTS.get((str(path), os.getcwd()), lambda: _load_file(path))


def _load_file(path: Path) -> Robot:
    """The robot of a parameter file or a URDF (load_robot)."""
    if path.suffix.lower() == ".urdf":
        return _from_chain(
            path,
            name=None,
            base_link=None,
            tip_link=None,
            circling=None,
            parameter_path=None,
            raw_redundancy=None,
        )
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise DescriptionError(path, "file", "expected a .yaml parameter file, a .urdf file or a directory")
    params = read_parameter_file(path)
    return _from_chain(
        params.urdf,
        name=params.name,
        base_link=params.base_link,
        tip_link=params.tip_link,
        circling=params.circling,
        parameter_path=path,
        raw_redundancy=params.raw_redundancy,
    )


def _is_description(file: Path) -> bool:
    """A YAML file of a description folder that declares the description format near its
    top (a site file or other YAML beside it does not)."""
    try:
        with file.open("rb") as handle:
            head = handle.read(4096)
    except OSError:
        return False
    return f"format: {FORMAT}".encode() in head
