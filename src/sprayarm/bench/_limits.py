"""Row 1L, beside row 1: one tick of the limits method (resolve.limits: the QP of the
tick within the joint and pump limits) called from Python, against its NumPy reference
and the same QP in split-variable form solved by daqp; and the whole controller step of
a tick with that method (control.kernels.controller_step)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from itertools import repeat
from typing import Any

import numpy as np

from sprayarm.bench._common import (
    FloatArray,
    Outcome,
    Row,
    anchor_row,
    check_line,
    skipped,
    verdict,
    well_conditioned_configurations,
)
from sprayarm.bench._timing import Timing, format_time, summarise, time_calls
from sprayarm.control.kernels import ControllerState, controller_step, controller_work
from sprayarm.control.params import controller_params
from sprayarm.control.reference import velocity_bounds
from sprayarm.hydraulics import load_hydraulics
from sprayarm.hydraulics import reference as hyd
from sprayarm.resolve import NullSpaceResolver
from sprayarm.resolve import limits_reference as reference
from sprayarm.resolve.limits import N_EQ, LimitsProblem, TickInput, limits_step_kernel, tick_problem
from sprayarm.robot.model import Robot

LIMITS_TARGET_NS = 25_000.0
CALLS_PER_BLOCK = 200
TICKS = 100
#: kernel and NumPy reference agree to this [rad/s, m/s]: the priority weights (about 1e5)
#: make the last digits of the multipliers, and of qdot, depend on the order of the sums
REFERENCE_TOLERANCE = 1e-7
#: daqp solves the split form with a proximal term of its own: a looser agreement
DAQP_TOLERANCE = 1e-5
DT = 1e-3


def cpu_time_calls(
    call: Callable[..., Any], arg_sets: Sequence[tuple[Any, ...]], *, blocks: int, calls: int
) -> Timing:
    """Like time_calls, on this thread's CPU clock (time.thread_time_ns): the time the
    calls ran, without the time the thread waited for a core on a shared machine."""
    for args in arg_sets[:100]:
        call(*args)
    samples = []
    for k in range(blocks):
        args = arg_sets[k % len(arg_sets)]
        start = time.thread_time_ns()
        for _ in repeat(None, calls):
            call(*args)
        samples.append((time.thread_time_ns() - start) / calls)
    return summarise(samples)


def _ticks(robot: Robot, count: int) -> list[TickInput]:
    """Ticks as the controller sees them: in-limit setpoints with |cos beta| >= 0.5, the
    reference 2 mm off, path velocities of 0.05 to 1.5 m/s in random directions (the
    faster ones saturate a joint or the pump), the bounds and flows of the hydraulics."""
    hydraulics = load_hydraulics(robot)
    resolver = NullSpaceResolver(robot)
    params = controller_params(
        robot, hydraulics, method="limits", resolver=resolver, hold_value=0.6, servo_gain=8.0, dt=DT
    )
    rng = np.random.default_rng(6)
    ticks = []
    for drawn in well_conditioned_configurations(robot, rng, count):
        q = np.clip(drawn, params.lower, params.upper)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        dxds = np.concatenate([direction * rng.uniform(0.05, 1.5), rng.normal(scale=0.1, size=2)])
        cap = np.minimum(hyd.velocity_capacity(hydraulics, q), params.joint_caps)
        low, high = velocity_bounds(q, cap, params.lower, params.upper, params.braking, DT)
        d_extend = hyd.flow_for_velocity(hydraulics, q, np.ones(len(q)))[0]
        d_retract = hyd.flow_for_velocity(hydraulics, q, -np.ones(len(q)))[0]
        x_ref = robot.task(q) + rng.normal(scale=2e-3, size=5)
        limits = (params.pump_limit, params.lower, params.upper)
        ticks.append(TickInput(q, x_ref, dxds, True, low, high, d_extend, d_retract, *limits))
    return ticks


def _daqp_solver(problem: LimitsProblem) -> tuple[Any, ...]:
    """The arguments of daqp.solve for the QP in split form y = [p, m, mu, sigma, T]."""
    n = len(problem.d_plus)
    expand = np.zeros((n + 3, 2 * n + 3))
    expand[:n, :n] = np.eye(n)
    expand[:n, n : 2 * n] = -np.eye(n)
    expand[n:, 2 * n :] = np.eye(3)
    hessian = expand.T @ np.diag(problem.h) @ expand + np.diag([1e-9] * (2 * n) + [0.0] * 3)
    linear = expand.T @ problem.g
    rows = problem.rows @ expand
    epigraph = np.concatenate([-problem.d_plus, -problem.d_minus, [0.0, 0.0, 1.0]])
    a = np.vstack([rows[:N_EQ], epigraph])
    high = -problem.rhs[N_EQ + 1 : N_EQ + 2 * n : 2]
    low = problem.rhs[N_EQ : N_EQ + 2 * n : 2]
    upper_simple = np.concatenate([np.maximum(high, 0.0), np.maximum(-low, 0.0), [1.0, 1.0, 1.0]])
    lower_simple = np.concatenate([np.zeros(2 * n), [0.0, 0.0, -1e30]])
    bupper = np.concatenate([upper_simple, np.zeros(N_EQ), [1e30]])
    blower = np.concatenate([lower_simple, np.zeros(N_EQ), [0.0]])
    sense = np.concatenate([np.zeros(2 * n + 3), np.full(N_EQ, 5), [0]]).astype(np.int32)
    return hessian, linear, a, bupper, blower, sense


def bench_limits(robot: Robot, *, blocks: int) -> Outcome:
    """limits_step_kernel from Python against the NumPy reference and daqp; the whole
    controller step with the limits method."""
    ticks = _ticks(robot, TICKS)
    resolver = NullSpaceResolver(robot)
    hydraulics = load_hydraulics(robot)
    params = controller_params(
        robot, hydraulics, method="limits", resolver=resolver, hold_value=0.6, servo_gain=8.0, dt=DT
    )
    packed = params.resolver
    gain = robot.redundancy.task_feedback_gain
    arg_sets = [
        (t.q, t.x_ref, t.dxds, True, packed, t.low, t.high, t.d_extend, t.d_retract, t.pump, t.lower, t.upper,
         np.empty(len(t.q)))
        for t in ticks
    ]  # fmt: skip
    outcomes = [limits_step_kernel(*a) for a in arg_sets]
    solved = sum(1 for o in outcomes if o[0] == 0)
    steps = [o[4] for o in outcomes]
    saturated = sum(1 for o in outcomes if o[2] < 1.0 - 1e-9)
    worst = 0.0
    for a, t in zip(arg_sets, ticks, strict=True):
        limits_step_kernel(*a)
        numpy = reference.limits_step(robot, t, task_feedback_gain=gain)
        worst = max(worst, float(np.abs(a[-1] - numpy.qdot).max()))
    line, passed = check_line(
        f"limits: max |qdot_kernel - qdot_numpy| over {len(ticks)} ticks", worst, REFERENCE_TOLERANCE
    )
    checks = [line]

    def numpy_step(tick: TickInput) -> FloatArray:
        return reference.limits_step(robot, tick, task_feedback_gain=gain).qdot

    ours = time_calls(limits_step_kernel, arg_sets, blocks=blocks, calls=CALLS_PER_BLOCK)
    ours_cpu = cpu_time_calls(limits_step_kernel, arg_sets, blocks=blocks, calls=CALLS_PER_BLOCK)
    states = [(t.q, np.zeros(5)) for t in ticks]
    step_cpu = cpu_time_calls(resolver.step, states, blocks=blocks, calls=CALLS_PER_BLOCK * 5)
    numpy_time = time_calls(numpy_step, [(t,) for t in ticks], blocks=max(blocks // 10, 5))
    figures: dict[str, Any] = {
        "median_ns": ours.median_ns,
        "p90_ns": ours.p90_ns,
        "blocks": ours.samples,
        "solved": solved,
        "ticks": len(ticks),
        "saturated_ticks": saturated,
        "steps_median": float(np.median(steps)),
        "steps_max": int(max(steps)),
        "ratio_numpy": numpy_time.median_ns / ours.median_ns,
        "cpu_median_ns": ours_cpu.median_ns,
        "cpu_p90_ns": ours_cpu.p90_ns,
        "nullspace_step_cpu_median_ns": step_cpu.median_ns,
    }
    versus = [
        f"CPU time {format_time(ours_cpu.median_ns)} median, {format_time(ours_cpu.p90_ns)} p90"
        f" ({ours_cpu.median_ns / step_cpu.median_ns:.1f}x row 1's step on the same clock)",
        f"{figures['ratio_numpy']:.0f}x faster than NumPy reference",
    ]
    failures = []
    if ours.median_ns > LIMITS_TARGET_NS:
        failures.append(f"{format_time(ours.median_ns)} > {format_time(LIMITS_TARGET_NS)}")
    if solved < len(ticks):
        failures.append(f"{len(ticks) - solved} of {len(ticks)} ticks not solved")
    daqp_what = "anchor: daqp.solve of the same QP in split form (qdot = p - m), the problem built beforehand"
    daqp_row = skipped("1Lb", daqp_what, "daqp not installed")
    try:
        import daqp
    except ImportError:
        daqp = None
    if daqp is not None:
        problems = [_daqp_solver(tick_problem(packed, t)) for t in ticks]
        n = len(ticks[0].q)
        worst = 0.0
        daqp_failed = 0
        for a, problem in zip(arg_sets, problems, strict=True):
            limits_step_kernel(*a)
            y, _, exitflag, _ = daqp.solve(*problem)
            if exitflag != 1:  # daqp's own verdict: not solved (the priority weights, about 1e5)
                daqp_failed += 1
                continue
            worst = max(worst, float(np.abs(a[-1] - (y[:n] - y[n : 2 * n])).max()))
        line, agree = check_line(
            f"limits: max |qdot_kernel - qdot_daqp| where daqp solved ({len(ticks) - daqp_failed} of"
            f" {len(ticks)} ticks)",
            worst,
            DAQP_TOLERANCE,
        )
        checks.append(line)
        passed = passed and agree
        figures["daqp_not_solved"] = daqp_failed
        daqp_time = time_calls(daqp.solve, problems, blocks=blocks, calls=CALLS_PER_BLOCK)
        figures["ratio_daqp"] = daqp_time.median_ns / ours.median_ns
        versus.append(
            f"daqp on the split form takes {figures['ratio_daqp']:.2f}x as long (and solves"
            f" {len(ticks) - daqp_failed} of {len(ticks)})"
        )
        daqp_row = anchor_row("1Lb", daqp_what, daqp_time.median_ns, daqp_time.p90_ns)
    row = Row(
        "1L",
        "limits step: resolve.limits.limits_step_kernel(q, x_ref, dxds, ...) from Python, one QP per tick",
        format_time(ours.median_ns),
        format_time(ours.p90_ns),
        "; ".join(versus) + f"; {saturated} of {len(ticks)} ticks saturated; active-set steps median"
        f" {figures['steps_median']:g}, max {figures['steps_max']}",
        f"<= {format_time(LIMITS_TARGET_NS)}",
        verdict(failures),
        not failures,
        figures,
    )
    numpy_row = anchor_row(
        "1La", "anchor: NumPy resolve.limits_reference.limits_step", numpy_time.median_ns, numpy_time.p90_ns
    )
    return Outcome([row, numpy_row, daqp_row, _controller_row(robot, ticks, params, blocks)], checks, passed)


def _controller_row(robot: Robot, ticks: list[TickInput], params: Any, blocks: int) -> Row:
    """The whole controller step of a tick with the limits method (resolution, bounds,
    flows, setpoint, servo, valve inverse) from Python: control.kernels.controller_step
    on a two-row path table through each tick's reference, the controller's state put
    back to the tick's before each call (np.copyto of the setpoint, included in the
    time), so that every call computes the same tick."""
    n = robot.n_joints
    arg_sets = []
    for t in ticks:
        path_x = np.vstack([t.x_ref, t.x_ref + t.dxds])
        path_dxds = np.vstack([t.dxds, t.dxds])
        state = ControllerState(t.q.copy(), np.zeros(n))
        reference = (path_x, path_dxds, 1.0, 0.0)  # the table, its spacing [s], s
        unit = (True, 1.0, 1)  # moving, speed scale, valves enabled
        step_args = (params, state, controller_work(n), *reference, *unit, t.q.copy(), np.empty(n))
        arg_sets.append((step_args, t.q))

    def tick(args: tuple[Any, ...], q_set: FloatArray) -> Any:
        np.copyto(args[1].q_set, q_set)
        return controller_step(*args)

    timing = time_calls(tick, arg_sets, blocks=blocks, calls=CALLS_PER_BLOCK)
    cpu = cpu_time_calls(tick, arg_sets, blocks=blocks, calls=CALLS_PER_BLOCK)
    return Row(
        "1Lc",
        "controller step with the limits method: control.kernels.controller_step(...) from Python",
        format_time(timing.median_ns),
        format_time(timing.p90_ns),
        f"CPU time {format_time(cpu.median_ns)} median, {format_time(cpu.p90_ns)} p90",
        f"<= {format_time(LIMITS_TARGET_NS)}",
        verdict([f"{format_time(timing.median_ns)} > {format_time(LIMITS_TARGET_NS)}"])
        if timing.median_ns > LIMITS_TARGET_NS
        else "met",
        timing.median_ns <= LIMITS_TARGET_NS,
        {
            "median_ns": timing.median_ns,
            "p90_ns": timing.p90_ns,
            "blocks": timing.samples,
            "cpu_median_ns": cpu.median_ns,
            "cpu_p90_ns": cpu.p90_ns,
        },
    )
