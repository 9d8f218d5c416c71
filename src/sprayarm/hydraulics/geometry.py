"""Actuator geometry in plain NumPy: cylinder length L(q), its rate dL/dq, and the
effective displacement D_i(q, direction), the oil volume per unit of joint motion.

Lever (a cylinder between two pivots about a revolute joint; r_a and r_b are the
distances of the pivots from the joint axis, q + phi0 the angle between them):

    L(q)  = sqrt(r_a^2 + r_b^2 - 2 r_a r_b cos(q + phi0))       [m]
    dL/dq = r_a r_b sin(q + phi0) / L(q)                        [m/rad]

Telescope (a cylinder along a prismatic joint): L(q) = L0 + q, dL/dq = 1.

Displacement [m^3/rad] or [m^3/m]: D = A |dL/dq| with A the piston (bore) area when the
cylinder extends and the annulus (bore minus rod) area when it retracts; a rotary
actuator has the same displacement both ways (dL/dq is taken as 1 there). Oil flow and
joint velocity are then Q = D qdot. These functions are the reference of the kernels'
inline helpers (kernels.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from sprayarm.hydraulics.params import HydraulicParams

FloatArray = NDArray[np.float64]

# actuator geometry codes (HydraulicParams.geometry; also used by the kernels)
ROTARY = 0  # rotary actuator or motor with gear: displacement per radian at the joint
LEVER = 1  # cylinder between two pivots about a revolute joint: L(q) by the law of cosines
TELESCOPE = 2  # cylinder along a prismatic joint: L(q) = L0 + q


def lever_length(base_pivot: Any, rod_pivot: Any, angle_offset: Any, q: Any) -> FloatArray:
    """L(q) = sqrt(r_a^2 + r_b^2 - 2 r_a r_b cos(q + phi0)) [m]; broadcasts."""
    ra, rb = np.asarray(base_pivot, dtype=float), np.asarray(rod_pivot, dtype=float)
    theta = np.asarray(q, dtype=float) + angle_offset
    squared = (ra * ra + rb * rb) - (2.0 * ra * rb) * np.cos(theta)
    return np.asarray(np.sqrt(np.maximum(squared, 0.0)))


def lever_length_rate(base_pivot: Any, rod_pivot: Any, angle_offset: Any, q: Any) -> FloatArray:
    """dL/dq = r_a r_b sin(q + phi0) / L(q) [m/rad] (0 where L = 0); broadcasts."""
    ra, rb = np.asarray(base_pivot, dtype=float), np.asarray(rod_pivot, dtype=float)
    theta = np.asarray(q, dtype=float) + angle_offset
    squared = (ra * ra + rb * rb) - (2.0 * ra * rb) * np.cos(theta)
    safe = np.where(squared > 0.0, squared, 1.0)
    return np.asarray(np.where(squared > 0.0, 0.5 * (2.0 * ra * rb) * np.sin(theta) / np.sqrt(safe), 0.0))


def cylinder_length(params: HydraulicParams, q: Any) -> FloatArray:
    """Pin-to-pin cylinder length L(q) [m] per joint, shape (n,); NaN for rotary actuators."""
    q = np.asarray(q, dtype=float)
    lever = lever_length(params.base_pivot_m, params.rod_pivot_m, params.angle_offset_rad, q)
    return np.where(
        params.geometry == LEVER,
        lever,
        np.where(params.geometry == TELESCOPE, params.length_at_zero_m + q, np.nan),
    )


def length_rate(params: HydraulicParams, q: Any) -> FloatArray:
    """dL/dq per joint [m/rad] or [m/m], shape (n,); 1 for telescopes and rotary actuators."""
    q = np.asarray(q, dtype=float)
    lever = lever_length_rate(params.base_pivot_m, params.rod_pivot_m, params.angle_offset_rad, q)
    return np.where(params.geometry == LEVER, lever, 1.0)


def displacement(params: HydraulicParams, q: Any, direction: Any) -> FloatArray:
    """Effective displacement D_i(q_i, direction_i) > 0 [m^3/rad] or [m^3/m], shape (n,).

    direction: sign of the joint motion (n,) or a scalar; >= 0 counts as positive. A
    cylinder extends when the motion has the sign of dL/dq (piston area), else retracts
    (annulus area); a rotary actuator has one displacement.
    """
    rate = length_rate(params, q)
    positive = np.broadcast_to(np.asarray(direction, dtype=float) >= 0.0, rate.shape)
    extending = positive == (rate >= 0.0)
    area = np.where(extending, params.piston_area_m2, params.annulus_area_m2)
    cylinder = area * np.abs(rate)
    return np.where(params.geometry == ROTARY, params.rotary_displacement_m3_per_rad, cylinder)
