"""Fuzzing the scenario loader: whatever a value of a scenario file is replaced with, or a
key dropped or added, load_scenario returns a Scenario or raises a ScenarioError
"FILE: line N: ..." (never a bare Python exception); a line, arc or raster that loads
builds its path or raises a ScenarioError naming the file."""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path
from typing import NamedTuple

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sprayarm.errors import ScenarioError
from sprayarm.sim.scenario import MAX_PATH_S, AreaPath, AutomaticPath, StreamPath, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
FILES = {path.name: path.read_text(encoding="utf-8") for path in sorted(SCENARIOS.glob("*.yaml"))}


class Scalar(NamedTuple):
    """A scalar of a scenario file: its text span; `key` says whether it is a key."""

    file: str
    start: int
    end: int
    key: bool


def scalars(name: str) -> list[Scalar]:
    found: list[Scalar] = []

    def walk(node: yaml.Node) -> None:
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                found.append(Scalar(name, key.start_mark.index, key.end_mark.index, True))
                walk(value)
        elif isinstance(node, yaml.SequenceNode):
            for item in node.value:
                walk(item)
        elif not node.style:  # plain scalars (block texts keep their layout)
            found.append(Scalar(name, node.start_mark.index, node.end_mark.index, False))

    walk(yaml.compose(FILES[name]))
    return found


SCALARS = [scalar for name in FILES for scalar in scalars(name)]

UNITS = st.sampled_from(["m", "mm", "deg", "rad", "s", "ms", "Hz", "m/s", "m3/h", "L/min", "", "kg"])
QUANTITY = st.tuples(
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.integers(-(10**400), 10**400).map(str),
        st.sampled_from(["0", "-0", "1e-300", "1e300", "0.001", "-1", ".5", "1_0", "0x10"]),
    ),
    UNITS,
).map(lambda pair: f"{pair[0]} {pair[1]}".strip())
GARBAGE = st.one_of(
    QUANTITY,
    QUANTITY,
    st.sampled_from(
        [
            "true",
            "null",
            "~",
            "''",
            "[]",
            "{}",
            "[1 m, 2 m]",
            "{a: 1}",
            "{kind: circular, diameter: 1 m, centre_height: 0 m}",
            "{kind: horseshoe}",
            "!!binary aGVsbG8=",
            "!!python/object:os.system ls",
            "2001-12-14",
            "*undefined",
            "&x 1 m",
            "[" * 70 + "]" * 70,
            "'" + "x" * 3000 + "'",
            "sc30",
            "nullspace",
            "constrained",
            "arc",
            "line",
            "raster",
            "stream",
            "area",
            "automatic",
            "circular",
            "T14",
            "t8.5",
            "profile.csv",
            "space-mouse.csv",
            "..",
            "/",
            "sprayarm-scenario/1",
            "reset",
        ]
    ),
    st.text(
        alphabet=st.characters(blacklist_categories=["Cs"], blacklist_characters="\n\r"), max_size=12
    ).map(lambda text: "'" + text.replace("'", "''") + "'"),
)


class Change(NamedTuple):
    scalar: Scalar
    text: str


CHANGE = st.one_of(
    st.builds(Change, st.sampled_from(SCALARS), GARBAGE),
    st.builds(
        Change, st.sampled_from([s for s in SCALARS if s.key]), st.sampled_from(["unknown", "kind", "from"])
    ),
)
LINE = re.compile(r"^(?P<file>.+?): line (?P<line>\d+): ")


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(FILES)), st.lists(CHANGE, min_size=1, max_size=3))
def test_corrupted_scenarios_raise_only_scenario_errors(name: str, changes: list[Change]) -> None:
    text = FILES[name]
    spans = {(c.scalar.start, c.scalar.end): c.text for c in changes if c.scalar.file == name}
    for (start, end), new in sorted(spans.items(), reverse=True):
        text = text[:start] + new + text[end:]
    with tempfile.TemporaryDirectory() as folder:
        for csv in SCENARIOS.glob("*.csv"):
            shutil.copy(csv, folder)
        path = Path(folder) / name
        path.write_text(text, encoding="utf-8")
        try:
            scenario = load_scenario(path)
        except ScenarioError as err:
            message = str(err)
            match = LINE.match(message)
            assert match is not None and match["file"] == str(path), message
            assert 1 <= int(match["line"]) <= text.count("\n") + 1, message
            assert len(message) < 1000, message
            return
        spec = scenario.trajectory
        if isinstance(spec, AreaPath | AutomaticPath | StreamPath):
            return  # planned from a scan, or a stream of its own file (test_stream.py)
        if spec.speed_m_s < 0.05:
            return  # a path of up to an hour: correct, but slow to build in a fuzz test
        try:
            table = scenario.path_table()
        except ScenarioError as err:
            assert str(err).startswith(f"{path}: line "), str(err)
            return
        assert table.duration_s <= MAX_PATH_S * 1.01 + 10.0  # the ramps come on top
