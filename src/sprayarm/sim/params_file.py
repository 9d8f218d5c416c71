"""The host parameters of a batch run from a site file: `sprayarm run SCENARIO --params
FILE` and the runs of `sprayarm tune`.

A site file (runtime.parameters, docs/parameters.md: YAML, `format: sprayarm-site/2`)
sets some host parameters; the others keep the robot's defaults. The controller of the
run takes them all (oil weights W, null-space gains k, task feedback gain, cap margin,
pump limit, ...). The scenario's own `method` and `servo_gain` apply unless the file
sets `method` or `servo_gain`: then the file's value replaces the scenario's, so that
the run, its summary.json and its report say what ran; `summary_entries` adds the file
and every parameter's value to summary.json.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from sprayarm._validate import load_yaml
from sprayarm.hydraulics import load_hydraulics
from sprayarm.robot import Robot, load_robot
from sprayarm.runtime.parameters import HostParameters
from sprayarm.sim.scenario import Scenario


def robot_parameters(robot: Robot) -> HostParameters:
    """The host parameters of a robot without a site file: its description's defaults."""
    return HostParameters.from_description(robot, load_hydraulics(robot))


def with_parameters(scenario: Scenario, parameters: HostParameters, keys: frozenset[str]) -> Scenario:
    """The scenario with the method and servo gain of `parameters` where `keys` (the
    site-file keys that were set) name them."""
    changes: dict[str, Any] = {}
    if "method" in keys:
        changes["method"] = parameters.choice("method")
    if "servo_gain" in keys:
        changes["servo_gain"] = parameters.number("servo_gain_per_s")
    return dataclasses.replace(scenario, **changes) if changes else scenario


def run_parameters(
    scenario: Scenario, path: str | Path, *, robot: Robot | None = None
) -> tuple[Scenario, HostParameters]:
    """The scenario and the host parameters of a run with the site file at `path` (module
    docstring). A bad file raises InputError naming the file, the line, the key, the value
    and what is valid, before any work."""
    robot = robot if robot is not None else load_robot(scenario.robot)
    parameters = robot_parameters(robot).with_site_file(path)  # every value checked
    return with_parameters(scenario, parameters, site_keys(path)), parameters


def site_keys(path: str | Path) -> frozenset[str]:
    """The keys under `parameters:` of a site file that HostParameters.with_site_file has
    read (so it is valid: a mapping with a mapping of parameters)."""
    document = load_yaml(Path(path).read_text(encoding="utf-8"))  # bounded, as every YAML reader
    return frozenset(str(key) for key in document["parameters"])


def summary_entries(path: str | Path, parameters: HostParameters) -> dict[str, Any]:
    """What summary.json of a run with a site file adds: the file and every host
    parameter of the run by its site-file key, in its edge unit ("1.5 m", "(37, 78, ...)")."""
    return {
        "params_file": str(path),
        "host_parameters": {spec.key: parameters.text(name) for name, spec in parameters.specs.items()},
    }
