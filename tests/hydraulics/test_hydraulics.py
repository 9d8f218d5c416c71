"""The hydraulic plant: geometry against finite differences, kernels against the NumPy
reference, flow conservation and sharing, spool dynamics, deadband, hard stops, encoders,
the steady-state inverse, input checks and oil use."""

from __future__ import annotations

import functools
import math

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sprayarm
from sprayarm.hydraulics import (
    LEVER,
    Plant,
    flow_history_volume,
    kernels,
    load_hydraulics,
    oil_flow,
    paper_coefficients,
    paper_oil_use,
    path_oil_volume,
    reference,
)
from sprayarm.hydraulics.geometry import cylinder_length, displacement, length_rate

N = 8
TELESCOPE_1, TELESCOPE_2 = 2, 5
SEED = 20240611
TOL = 1e-12


@pytest.fixture(scope="module")
def params(robot):
    return load_hydraulics(robot)


@pytest.fixture(scope="module")
def packed(params):
    return kernels.pack_hydraulics(params)


def mid_pose(params) -> np.ndarray:
    return np.where(np.isfinite(params.lower), 0.5 * (params.lower + params.upper), 0.0)


def random_q(params, rng, count) -> np.ndarray:
    return rng.uniform(params.lower, params.upper, size=(count, params.n_joints))


def settled(packed, q, command, substeps=1):
    """One kernel step from a spool already at the command's target (tau small next to
    nothing: spool = command inside (deadband, saturation) is set directly)."""
    q = np.array(q, dtype=float)
    qdot = np.zeros(N)
    spool = np.array(command, dtype=float)  # deadband 0.1: targets of +-1 are +-1
    flows = np.zeros(N)
    demand, factor = kernels.plant_advance(
        q, qdot, spool, np.array(command, dtype=float), 1e-3, substeps, packed, flows
    )
    return q, qdot, flows, demand, factor


# -- geometry ----------------------------------------------------------------------------------


def test_length_rate_matches_central_differences(params):
    """dL/dq of every cylinder against central differences of L(q), to 1e-9."""
    rng = np.random.default_rng(SEED)
    h = 1e-6
    for q in random_q(params, rng, 50):
        numeric = np.zeros(N)
        for i in np.flatnonzero(params.cylinder):
            up, down = q.copy(), q.copy()
            up[i] += h
            down[i] -= h
            numeric[i] = (cylinder_length(params, up)[i] - cylinder_length(params, down)[i]) / (2 * h)
        cyl = params.cylinder
        np.testing.assert_allclose(length_rate(params, q)[cyl], numeric[cyl], rtol=0, atol=1e-9)


def test_kernel_length_rate_equals_geometry(params, packed):
    rng = np.random.default_rng(SEED + 1)

    @nb.njit
    def rates(q, packed):  # type: ignore[no-untyped-def]
        out = np.empty(q.shape[0])
        for i in range(q.shape[0]):
            b = kernels.HEADER + kernels.JOINT_STRIDE * i
            out[i] = kernels.length_rate_of(
                packed[b + kernels.GEOMETRY],
                packed[b + kernels.LEVER_SUM],
                packed[b + kernels.LEVER_PROD],
                packed[b + kernels.OFFSET],
                q[i],
            )
        return out

    for q in random_q(params, rng, 20):
        np.testing.assert_allclose(rates(q, packed), length_rate(params, q), rtol=TOL, atol=0)


def test_extending_uses_the_piston_area(params, robot):
    """Cylinders: D(+) / D(-) = piston / annulus area > 1; rotary: the same both ways."""
    q = mid_pose(params)
    extend, retract = displacement(params, q, 1.0), displacement(params, q, -1.0)
    cyl = params.cylinder
    assert (retract[cyl] < extend[cyl]).all()
    np.testing.assert_allclose(
        extend[cyl] / retract[cyl], params.piston_area_m2[cyl] / params.annulus_area_m2[cyl], rtol=1e-14
    )
    np.testing.assert_array_equal(extend[~cyl], retract[~cyl])
    np.testing.assert_array_equal(extend[~cyl], params.rotary_displacement_m3_per_rad[~cyl])
    # telescopes: D is the area itself, independent of q
    assert extend[TELESCOPE_1] == params.piston_area_m2[TELESCOPE_1]


def test_packed_layout(params, packed):
    assert packed.shape == (kernels.packed_length(N),)
    assert not packed.flags.writeable
    assert packed[0] == N
    assert packed[1] == params.pump.max_flow_m3s
    row = packed[kernels.HEADER + kernels.JOINT_STRIDE * TELESCOPE_1 :][: kernels.JOINT_STRIDE]
    assert row[kernels.RATED] == params.rated_flow_m3s[TELESCOPE_1]
    assert row[kernels.LEVER_SUM] == params.length_at_zero_m[TELESCOPE_1]
    assert row[kernels.UPPER] == 1.85


# -- kernels against the NumPy reference -------------------------------------------------------


def random_states(params, rng, count):
    """(q, qdot, spool, command, dt, substeps): q inside the range, on or near a limit, commands
    beyond [-1, 1], inside the deadband, NaN and inf among them."""
    for _ in range(count):
        q = random_q(params, rng, 1)[0]
        which = rng.random(N)
        near = rng.uniform(0.0, 2e-4, N)  # within a sub-step's travel of the stop
        q = np.where(which < 0.1, params.lower, np.where(which < 0.2, params.upper, q))
        q = np.where((which >= 0.2) & (which < 0.3), params.lower + near, q)
        q = np.where((which >= 0.3) & (which < 0.4), params.upper - near, q)
        command = rng.uniform(-1.5, 1.5, N)
        command[rng.random(N) < 0.1] = rng.uniform(-0.1, 0.1)
        special = rng.random(N)
        command[special < 0.03] = np.nan
        command[(special >= 0.03) & (special < 0.06)] = np.inf
        yield (
            q,
            rng.uniform(-0.5, 0.5, N),
            rng.uniform(-1.0, 1.0, N),
            command,
            float(rng.uniform(1e-4, 0.05)),
            int(rng.integers(1, 9)),
        )


def test_plant_advance_matches_reference(params, packed):
    rng = np.random.default_rng(SEED + 2)
    for q, qdot, spool, command, dt, substeps in random_states(params, rng, 300):
        expected = reference.advance(params, q, qdot, spool, command, dt, substeps)
        q_k, qdot_k, spool_k, flows = q.copy(), qdot.copy(), spool.copy(), np.full(N, np.nan)
        demand, factor = kernels.plant_advance(q_k, qdot_k, spool_k, command, dt, substeps, packed, flows)
        np.testing.assert_allclose(q_k, expected.q, rtol=0, atol=TOL)
        np.testing.assert_allclose(qdot_k, expected.qdot, rtol=0, atol=TOL)
        np.testing.assert_allclose(spool_k, expected.spool, rtol=0, atol=TOL)
        np.testing.assert_allclose(flows, expected.flows, rtol=TOL, atol=1e-18)
        assert demand == pytest.approx(expected.pump_demand_m3s, rel=TOL, abs=1e-18)
        assert factor == pytest.approx(expected.supply_factor, rel=TOL)


def test_steady_state_kernels_match_reference(params, packed):
    rng = np.random.default_rng(SEED + 3)
    out = np.empty(N)
    for q in random_q(params, rng, 100):
        qdot = rng.uniform(-0.8, 0.8, N) * np.where(rng.random(N) < 0.1, 0.0, 1.0)
        assert kernels.velocity_capacity(q, packed, out) == kernels.OK
        np.testing.assert_allclose(out, reference.velocity_capacity(params, q), rtol=TOL)
        assert kernels.valve_command_for_velocity(q, qdot, packed, out) == kernels.OK
        np.testing.assert_allclose(
            out, reference.valve_command_for_velocity(params, q, qdot), rtol=TOL, atol=0
        )
        total = kernels.flow_for_velocity(q, qdot, packed, out)
        flows, expected_total = reference.flow_for_velocity(params, q, qdot)
        np.testing.assert_allclose(out, flows, rtol=TOL, atol=0)
        assert total == pytest.approx(expected_total, rel=TOL)
        noise = rng.standard_normal(N)
        assert kernels.encoder_read(q, noise, packed, out) == kernels.OK
        np.testing.assert_allclose(out, reference.encoder_read(params, q, noise), rtol=0, atol=TOL)


def test_bad_calls_leave_the_state_alone(packed):
    """Wrong lengths or a bad dt: NaN results or a status, nothing written."""
    q, qdot, spool, flows = np.zeros(N), np.zeros(N), np.zeros(N), np.full(N, 7.0)
    for args in [
        (np.zeros(7), qdot, spool, np.ones(N), 1e-3, 4, packed, flows),
        (q, qdot, spool, np.ones(N), 0.0, 4, packed, flows),
        (q, qdot, spool, np.ones(N), math.nan, 4, packed, flows),
        (q, qdot, spool, np.ones(N), 11.0, 4, packed, flows),
    ]:
        assert all(math.isnan(v) for v in kernels.plant_advance(*args))
    np.testing.assert_array_equal(flows, 7.0)
    np.testing.assert_array_equal(spool, 0.0)
    out = np.full(N, 7.0)
    assert kernels.valve_command_for_velocity(q, np.zeros(5), packed, out) == kernels.BAD_LENGTH + 10
    assert kernels.velocity_capacity(q, packed, np.zeros(3)) == kernels.BAD_LENGTH + 20
    assert kernels.encoder_read(q, np.zeros(N), packed, np.zeros(9)) == kernels.BAD_LENGTH + 30
    assert math.isnan(kernels.flow_for_velocity(q, np.zeros(2), packed, out))
    np.testing.assert_array_equal(out, 7.0)


def test_callable_from_another_numba_kernel(params, packed):
    """The simulation loop calls the typed entry point and the inline helper from its own
    kernel; both agree with calls from Python."""

    @nb.njit
    def loop(q, command, packed, ticks, inline):  # type: ignore[no-untyped-def]
        n = q.shape[0]
        qdot, spool, flows = np.zeros(n), np.zeros(n), np.zeros(n)
        demand = 0.0
        for _ in range(ticks):
            if inline:
                demand += kernels.plant_advance_inline(q, qdot, spool, command, 1e-3, 4, packed, flows)[0]
            else:
                demand += kernels.plant_advance(q, qdot, spool, command, 1e-3, 4, packed, flows)[0]
        return demand

    command = np.linspace(-1.0, 1.0, N)
    q0 = mid_pose(params)
    results = []
    for inline in (True, False):
        q = q0.copy()
        results.append((loop(q, command, packed, 200, inline), q))
    plant = Plant(params, q0)
    demand = sum(plant.step(command, 1e-3).pump_demand_m3s for _ in range(200))
    for total, q in results:
        assert total == pytest.approx(demand, rel=1e-14)
        np.testing.assert_allclose(q, plant.q, rtol=0, atol=1e-14)


# -- pump and flow sharing ---------------------------------------------------------------------


@functools.cache
def sc30_plant():
    """(params, packed) of the sc30, loaded once (hypothesis runs many examples)."""
    params = load_hydraulics(sprayarm.load_robot())
    return params, kernels.pack_hydraulics(params)


unit_commands = st.lists(st.floats(-1.0, 1.0), min_size=N, max_size=N).map(np.array)


@settings(max_examples=300, deadline=None)
@given(command=unit_commands, spool=unit_commands, substeps=st.integers(1, 6))
def test_delivered_flow_never_exceeds_the_pump(command, spool, substeps):
    params, packed = sc30_plant()
    q, qdot, flows = mid_pose(params), np.zeros(N), np.zeros(N)
    demand, factor = kernels.plant_advance(q, qdot, spool.copy(), command, 1e-3, substeps, packed, flows)
    pump = params.pump.max_flow_m3s
    assert np.abs(flows).sum() <= pump + 1e-12
    assert 0.0 < factor <= 1.0
    if substeps == 1:  # one sub-step: delivered = demand when it fits, else the pump
        assert np.abs(flows).sum() == pytest.approx(min(demand, pump), rel=1e-12, abs=1e-18)
        assert factor == pytest.approx(1.0 if demand <= pump else pump / demand, rel=1e-15)


def test_flow_sharing_scales_every_joint_alike(params, packed):
    """All valves open: each joint gets the same fraction supply / demand of its flow."""
    command = np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0])
    _, qdot, flows, demand, factor = settled(packed, mid_pose(params), command)
    pump = params.pump.max_flow_m3s
    assert demand == pytest.approx(params.rated_flow_m3s.sum(), rel=1e-15)
    assert factor == pytest.approx(pump / demand, rel=1e-15)
    np.testing.assert_allclose(flows / (params.rated_flow_m3s * command), factor, rtol=1e-14)
    free = reference.steady_velocity(params, mid_pose(params), command)
    np.testing.assert_allclose(qdot / free, factor, rtol=1e-14)
    assert np.abs(flows).sum() == pytest.approx(pump, rel=1e-14)


def test_telescope_1_alone_takes_most_of_the_pump(params, packed):
    command = np.zeros(N)
    command[TELESCOPE_1] = 1.0
    _, _, flows, demand, factor = settled(packed, mid_pose(params), command)
    assert factor == 1.0
    assert flows[TELESCOPE_1] > 0.6 * params.pump.max_flow_m3s
    assert demand == flows[TELESCOPE_1]


def test_both_telescopes_starve_the_pump(params, packed):
    """Joints 3 and 6 at full command together exceed the pump (supply_factor < 1)."""
    command = np.zeros(N)
    command[[TELESCOPE_1, TELESCOPE_2]] = 1.0
    _, _, flows, demand, factor = settled(packed, mid_pose(params), command)
    assert demand > params.pump.max_flow_m3s
    assert factor < 1.0
    assert factor == pytest.approx(params.pump.max_flow_m3s / demand, rel=1e-15)
    assert flows.sum() == pytest.approx(params.pump.max_flow_m3s, rel=1e-14)


# -- valve dynamics ----------------------------------------------------------------------------


def test_spool_step_response_is_first_order(params):
    """A full-command step: 63.2 % of the spool travel after tau, within the explicit
    sub-step error (exactly Euler's 1 - (1 - h/tau)^k)."""
    tau = params.spool_time_constant_s[0]
    substeps = 50
    plant = Plant(params, mid_pose(params), substeps=substeps)
    command = np.zeros(N)
    command[0] = 1.0
    spool = plant.step(command, tau).spool[0]
    h = tau / substeps
    assert spool == pytest.approx(1.0 - (1.0 - h / tau) ** substeps, rel=1e-12)
    assert abs(spool - (1.0 - math.exp(-1.0))) < h / tau
    # and over 5 tau at a 1 kHz tick with 4 sub-steps
    plant.reset(mid_pose(params))
    dt, h = 1e-3, 1e-3 / 4
    for tick in range(1, 251):
        spool = plant.step(command, dt).spool[0]
        assert abs(spool - (1.0 - math.exp(-tick * dt / tau))) < h / tau


def test_commands_inside_the_deadband_do_not_move(params):
    plant = Plant(params, mid_pose(params))
    q0 = plant.q
    command = 0.999 * params.deadband * np.array([1, -1, 1, -1, 1, -1, 1, -1])
    for _ in range(500):
        result = plant.step(command, 1e-3)
    np.testing.assert_array_equal(result.q, q0)
    np.testing.assert_array_equal(result.flows_m3s, 0.0)
    assert result.pump_demand_m3s == 0.0 and result.supply_factor == 1.0
    # just outside, every joint moves, in the command's direction
    result = plant.step(1.02 * params.deadband * np.sign(command), 0.2)
    assert (np.sign(result.q - q0) == np.sign(command)).all()


def test_spool_target_is_continuous_at_the_deadband(params):
    deadband = params.deadband
    below = reference.spool_target(params, deadband)
    above = reference.spool_target(params, deadband * (1 + 1e-12))
    np.testing.assert_array_equal(below, 0.0)
    np.testing.assert_allclose(above, 0.0, atol=1e-11)
    np.testing.assert_array_equal(reference.spool_target(params, params.saturation), 1.0)
    np.testing.assert_array_equal(reference.spool_target(params, -5.0), -1.0)


def test_hard_stops(params):
    """A joint driven into its limit stops on it (never beyond), draws no oil there, and
    leaves it when driven back."""
    q0 = mid_pose(params)
    q0[TELESCOPE_1] = params.upper[TELESCOPE_1] - 0.01
    plant = Plant(params, q0)
    command = np.zeros(N)
    command[TELESCOPE_1] = 1.0
    for _ in range(300):
        result = plant.step(command, 1e-3)
        assert result.q[TELESCOPE_1] <= params.upper[TELESCOPE_1]
    assert result.q[TELESCOPE_1] == params.upper[TELESCOPE_1]
    assert result.qdot[TELESCOPE_1] == 0.0
    assert result.flows_m3s[TELESCOPE_1] == 0.0 and result.pump_demand_m3s == 0.0
    command[TELESCOPE_1] = -1.0
    for _ in range(100):
        result = plant.step(command, 1e-3)
    assert result.q[TELESCOPE_1] < params.upper[TELESCOPE_1]
    assert result.qdot[TELESCOPE_1] < 0.0


def test_stop_within_a_substep_cuts_the_flow_to_the_travel(params, packed):
    """Reaching the stop inside a sub-step: the oil delivered is the displacement of the
    travel left, not the valve's flow."""
    q = mid_pose(params)
    q[TELESCOPE_1] = params.upper[TELESCOPE_1] - 1e-4
    qdot, flows = np.zeros(N), np.zeros(N)
    spool = np.zeros(N)
    spool[TELESCOPE_1] = 1.0
    kernels.plant_advance(q, qdot, spool, spool.copy(), 1e-3, 1, packed, flows)
    assert q[TELESCOPE_1] == params.upper[TELESCOPE_1]
    assert flows[TELESCOPE_1] * 1e-3 == pytest.approx(1e-4 * params.piston_area_m2[TELESCOPE_1], rel=1e-9)


# -- encoders ----------------------------------------------------------------------------------


def test_encoder_quantization(params):
    plant = Plant(params)
    rng = np.random.default_rng(SEED + 4)
    step = params.encoder_step
    for q in random_q(params, rng, 200):
        plant.reset(q)
        reading = plant.read_encoders()
        assert (np.abs(reading - q) <= 0.5 * step * (1 + 1e-9)).all()
        np.testing.assert_allclose(reading / step, np.round(reading / step), rtol=0, atol=1e-6)
    on_grid = np.round(mid_pose(params) / step) * step
    plant.reset(np.clip(on_grid, params.lower, params.upper))
    np.testing.assert_allclose(plant.read_encoders(), plant.q, rtol=0, atol=1e-15)


def test_encoder_noise_statistics(params):
    """With a fixed seed, (reading - quantized) / sigma has mean 0 and std 1 (to 4 sigma
    of the sample statistics)."""
    plant = Plant(params, mid_pose(params))
    quantized = plant.read_encoders()
    rng = np.random.default_rng(SEED + 5)
    count = 20_000
    residuals = np.array([plant.read_encoders(rng.standard_normal(N)) for _ in range(count)]) - quantized
    scaled = residuals / params.encoder_noise_sigma
    assert np.abs(scaled.mean(axis=0)).max() < 4 / math.sqrt(count)
    assert np.abs(scaled.std(axis=0) - 1.0).max() < 4 / math.sqrt(2 * count)
    again = Plant(params, mid_pose(params))
    rng = np.random.default_rng(SEED + 5)
    np.testing.assert_array_equal(again.read_encoders(rng.standard_normal(N)), residuals[0] + quantized)


# -- the steady-state inverse ------------------------------------------------------------------


def test_valve_command_inverts_the_steady_state(params):
    """command -> steady velocity -> the same command, for commands between the deadband
    and the saturation, over random poses."""
    plant = Plant(params)
    rng = np.random.default_rng(SEED + 6)
    span = params.saturation - params.deadband
    for q in random_q(params, rng, 100):
        command = np.sign(rng.uniform(-1, 1, N)) * (params.deadband + rng.uniform(1e-6, 1.0, N) * span)
        velocity = reference.steady_velocity(params, q, command)
        np.testing.assert_allclose(plant.valve_command_for_velocity(q, velocity), command, rtol=1e-12)
    too_fast = 10.0 * plant.velocity_capacity(q) * np.sign(rng.uniform(-1, 1, N))
    np.testing.assert_array_equal(plant.valve_command_for_velocity(q, too_fast), np.sign(too_fast))
    np.testing.assert_array_equal(plant.valve_command_for_velocity(q, np.zeros(N)), 0.0)


def test_plant_settles_at_the_wanted_velocity(params):
    """Commands from the inverse model: after 20 tau the plant moves at qdot_wanted (the
    demand fits the pump). Telescopes and rotary actuators to e^-20; levers to 1e-3, as
    their spools lag tau behind a command that follows the changing moment arm."""
    q0 = mid_pose(params)
    plant = Plant(params, q0)
    wanted = 0.3 * sprayarm.load_robot().velocity_limits * np.array([1, -1, 1, 1, -1, -1, 1, -1])
    assert plant.flow_for_velocity(q0, wanted).total_m3s < params.pump.max_flow_m3s
    for _ in range(1000):
        command = plant.valve_command_for_velocity(plant.q, wanted)
        result = plant.step(command, 1e-3)
    lever = params.geometry == LEVER
    np.testing.assert_allclose(result.qdot[~lever], wanted[~lever], rtol=1e-8)
    np.testing.assert_allclose(result.qdot[lever], wanted[lever], rtol=1e-3)
    assert result.supply_factor == 1.0


def test_velocity_capacity_is_the_slower_direction(params):
    plant = Plant(params)
    q = mid_pose(params)
    capacity = plant.velocity_capacity(q)
    np.testing.assert_allclose(capacity, params.rated_flow_m3s / displacement(params, q, 1.0), rtol=1e-15)
    np.testing.assert_array_less(capacity - 1e-15, params.rated_flow_m3s / displacement(params, q, -1.0))


# -- input checks --------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_commands_raise(params, bad):
    plant = Plant(params)
    command = np.zeros(N)
    command[3] = bad
    with pytest.raises(sprayarm.InputError, match=r"command: entries \[3\]"):
        plant.step(command, 1e-3)
    np.testing.assert_array_equal(plant.spool, 0.0)


def test_other_bad_input_raises(params):
    plant = Plant(params)
    with pytest.raises(sprayarm.InputError, match="command: shape"):
        plant.step(np.zeros(9), 1e-3)
    for dt in (0.0, -1e-3, math.nan, 20.0, "1e-3", True):
        with pytest.raises(sprayarm.InputError, match="dt:"):
            plant.step(np.zeros(N), dt)  # type: ignore[arg-type]
    q = mid_pose(params)
    q[TELESCOPE_2] = 3.5
    with pytest.raises(sprayarm.InputError, match="telescope_2"):
        Plant(params, q)
    for substeps in (0, 2.5, True):
        with pytest.raises(sprayarm.InputError, match="substeps"):
            Plant(params, substeps=substeps)  # type: ignore[arg-type]
    with pytest.raises(sprayarm.InputError, match="noise"):
        plant.read_encoders([math.nan] * N)


def test_kernel_treats_nan_command_as_neutral(params, packed):
    """Inside the compiled loop a NaN command closes the valve; +-inf clips to +-1."""
    q, qdot, spool, flows = mid_pose(params), np.zeros(N), np.zeros(N), np.zeros(N)
    command = np.full(N, np.nan)
    command[0], command[1] = np.inf, -np.inf
    kernels.plant_advance(q, qdot, spool, command, 1.0, 100, packed, flows)
    np.testing.assert_array_equal(spool[2:], 0.0)
    np.testing.assert_allclose(spool[:2], [1.0, -1.0], atol=1e-8)


# -- oil use -------------------------------------------------------------------------------------


def test_paper_oil_use(robot):
    """Eq. (11) with W = diag(w^2) (eq. 13): w = sqrt(37, 78, 100, 39, 25, 25, 12, 9)."""
    np.testing.assert_allclose(paper_coefficients(robot) ** 2, [37, 78, 100, 39, 25, 25, 12, 9], rtol=1e-15)
    qdot = np.array([0.1, -0.1, 0.2, 0.0, 0.1, -0.3, 0.5, 0.5])
    use = paper_oil_use(robot, qdot)
    np.testing.assert_allclose(use.per_joint, np.sqrt(robot.redundancy.weights) * np.abs(qdot), rtol=1e-15)
    assert use.total == pytest.approx(use.per_joint.sum(), rel=1e-15)
    assert paper_oil_use(robot, -qdot).total == use.total


def test_physical_oil_flow_and_volume(params):
    plant = Plant(params)
    rng = np.random.default_rng(SEED + 7)
    q = random_q(params, rng, 1)[0]
    qdot = rng.uniform(-0.3, 0.3, N)
    flow = oil_flow(params, q, qdot)
    demand = plant.flow_for_velocity(q, qdot)
    np.testing.assert_allclose(flow.per_joint, demand.per_joint_m3s, rtol=1e-14)
    assert flow.total == pytest.approx(demand.total_m3s, rel=1e-14)
    # telescope 1 over its stroke, out and back: piston then annulus volume
    path = np.tile(mid_pose(params), (3, 1))
    path[:, TELESCOPE_1] = [0.0, 1.85, 0.0]
    volume = path_oil_volume(params, path)
    area = params.piston_area_m2[TELESCOPE_1] + params.annulus_area_m2[TELESCOPE_1]
    assert volume.total_m3 == pytest.approx(1.85 * area, rel=1e-14)
    assert volume.total_litres == pytest.approx(1.85 * area * 1000, rel=1e-14)  # 21.9 L


def test_flow_history_matches_path_volume(params):
    """The plant's delivered flows integrate to the geometric volume of its path."""
    q0 = mid_pose(params)
    plant = Plant(params, q0)
    command = np.array([0.6, 0.5, -0.7, 0.4, -0.5, 0.6, 0.8, -0.9])
    flows, path = [], [plant.q]
    for _ in range(1500):
        result = plant.step(command, 1e-3)
        flows.append(result.flows_m3s)
        path.append(result.q)
    from_flows = flow_history_volume(np.array(flows), 1e-3)
    from_path = path_oil_volume(params, np.array(path))
    np.testing.assert_allclose(from_flows.per_joint_m3, from_path.per_joint_m3, rtol=1e-5)
