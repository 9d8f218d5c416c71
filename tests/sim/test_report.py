"""report.html of a run: one axis per quantity with its unit, the limiting joint as steps,
and the area sections on the same colour scale as `sprayarm layer`'s thickness.html.
Checked on the figure JSON written into the pages (no browser)."""

from __future__ import annotations

import base64
import json
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sprayarm.io import write_thickness_html
from sprayarm.io.thickness_map import MARGIN_LABEL, ZONE_TABLE_CSS, thickness_color_scale, thickness_section
from sprayarm.sim.report import LIMIT_POINTS, REPORT_POINTS, SPEED_FACTOR_RANGE, limit_changes, write_report
from sprayarm.sim.run import RunResult, run_scenario
from sprayarm.sim.scenario import load_scenario
from sprayarm.spray.cells import cylinder_patch

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "side-wall-stroke.yaml"
TARGET_M = 0.08


@pytest.fixture(scope="module")
def result() -> RunResult:
    return run_scenario(load_scenario(SCENARIO), progress=False)


def decoded(value: Any) -> Any:
    """plotly's JSON with its typed arrays ({"dtype", "bdata", "shape"}) as NumPy arrays."""
    if isinstance(value, dict) and "bdata" in value and "dtype" in value:
        array = np.frombuffer(base64.b64decode(value["bdata"]), dtype=np.dtype(value["dtype"]))
        if "shape" in value:
            array = array.reshape([int(n) for n in str(value["shape"]).split(",")])
        return array
    if isinstance(value, dict):
        return {key: decoded(item) for key, item in value.items()}
    if isinstance(value, list):
        return [decoded(item) for item in value]
    return value


def figures(page: str) -> dict[str, tuple[list[dict[str, Any]], dict[str, Any]]]:
    """div id -> (traces, layout) of every Plotly.newPlot call in the page."""
    reader = json.JSONDecoder()
    out = {}
    for match in re.finditer(r'Plotly\.newPlot\(\s*"([^"]+)",\s*', page):
        data, end = reader.raw_decode(page, match.end())
        layout, _ = reader.raw_decode(page, re.compile(r",\s*").match(page, end).end())  # type: ignore[union-attr]
        out[match.group(1)] = (decoded(data), decoded(layout))
    return out


def axis_key(trace: dict[str, Any]) -> str:
    """The layout key of the trace's y axis ("y3" -> "yaxis3")."""
    return "yaxis" + str(trace.get("yaxis", "y"))[1:]


def by_name(traces: list[dict[str, Any]], name: str) -> dict[str, Any]:
    found = [trace for trace in traces if trace.get("name") == name]
    assert len(found) == 1, [trace.get("name") for trace in traces]
    return found[0]


def test_each_quantity_has_its_own_axis_with_its_unit(result: RunResult, tmp_path: Path) -> None:
    page = write_report(result, tmp_path / "report.html").read_text(encoding="utf-8")
    traces, layout = figures(page)["run"]
    speed = by_name(traces, "path speed factor")
    oil = by_name(traces, "oil used [L]")
    angle = by_name(traces, "angle error [deg]")
    position = by_name(traces, "position error [mm]")
    assert len({axis_key(trace) for trace in (speed, oil, angle, position)}) == 4
    for trace, unit in ((speed, "[-]"), (oil, "[L]"), (angle, "[deg]"), (position, "[mm]")):
        axis = layout[axis_key(trace)]
        assert axis["title"]["text"].endswith(unit)
        assert [t["name"] for t in traces if axis_key(t) == axis_key(trace)] == [trace["name"]]
    assert layout[axis_key(speed)]["range"] == list(SPEED_FACTOR_RANGE)
    assert "range" not in layout[axis_key(oil)]  # the oil keeps its own autorange [L]
    assert np.asarray(oil["y"]).max() > SPEED_FACTOR_RANGE[1]  # it would flatten the factor
    assert np.allclose(speed["y"], (result.sigma * result.mu)[:: max(1, len(result.time_s) // 4000)])
    titles = {note["text"] for note in layout["annotations"]}
    assert {"jet angle error [deg]", "nozzle position error [mm]", "oil used [L]"} <= titles
    # angles of the revolute joints in degrees, the telescopes in metres, on two axes
    revolute = by_name(traces, "boom_slew [deg]")
    prismatic = by_name(traces, "telescope_1 [m]")
    assert axis_key(revolute) != axis_key(prismatic)
    assert np.allclose(revolute["y"][0], np.degrees(result.q[0, 0]))
    assert ZONE_TABLE_CSS in page[: page.index("<body>")]


def test_limit_changes_keeps_every_change() -> None:
    series = np.array([-1, -1, 3, -1, -1, 8, 8, 8, -1], dtype=float)
    assert limit_changes(series).tolist() == [0, 2, 3, 5, 8]
    assert limit_changes(np.full(5, -1.0)).tolist() == [0, 4]
    assert limit_changes(np.zeros(0)).tolist() == []


def test_the_limiting_joint_has_a_row_of_its_own(result: RunResult, tmp_path: Path) -> None:
    count = len(result.joint_names)
    limited = np.full(len(result.time_s), -1.0)
    limited[1000:1002] = 3  # two ticks: a stride of the traces would drop them
    limited[4000:6000] = count  # the pump
    changed = replace(result, limited_by=limited)
    page = write_report(changed, tmp_path / "report.html").read_text(encoding="utf-8")
    traces, layout = figures(page)["run"]
    trace = by_name(traces, "limited by")
    assert trace["line"]["shape"] == "hv"
    x, y = np.asarray(trace["x"], dtype=float), np.asarray(trace["y"], dtype=float)
    drawn = y[np.searchsorted(x, result.time_s, side="right") - 1]  # the step value at every tick
    assert np.array_equal(drawn, limited)
    axis = layout[axis_key(trace)]
    assert axis["tickvals"] == list(range(-1, count + 1))
    assert axis["ticktext"] == ["none", *result.joint_names, "pump"]
    assert [t["name"] for t in traces if axis_key(t) == axis_key(trace)] == ["limited by"]


def test_a_chattering_limit_is_sampled_and_unknown_joint_kinds_keep_their_values(
    result: RunResult, tmp_path: Path
) -> None:
    chatter = np.where(np.arange(len(result.time_s)) % 2 == 0, -1.0, 2.0)
    assert len(limit_changes(chatter)) > LIMIT_POINTS
    renamed = tuple(f"axis {i}" for i in range(len(result.joint_names)))  # not the robot's joints
    page = write_report(replace(result, limited_by=chatter, joint_names=renamed), tmp_path / "r.html")
    traces, layout = figures(page.read_text(encoding="utf-8"))["run"]
    sampled = by_name(traces, "limited by (sampled)")
    assert np.array_equal(sampled["x"], by_name(traces, "oil used [L]")["x"])  # sampled as the rest
    assert len(sampled["x"]) < 2 * REPORT_POINTS
    joint = by_name(traces, "axis 2")  # telescope 1, drawn as it is [m], not converted to degrees
    assert np.allclose(joint["y"][0], result.q[0, 2])
    assert layout[axis_key(joint)]["title"]["text"] == "q [rad, m]"


def test_area_report_and_thickness_html_share_the_colour_scale(result: RunResult, tmp_path: Path) -> None:
    cells = cylinder_patch(radius_m=5.0, length_m=2.0, arc_from_rad=0.5, arc_to_rad=2.5, cell_m=0.25)
    index = cells.grid_index
    assert index is not None
    stations = cells.stations()
    selected = (stations >= 0.5) & (stations < 1.5) & (index[:, 1] >= 1) & (index[:, 1] <= 5)
    thickness = np.where(selected, TARGET_M, 0.01)  # every selected cell on target, a thin margin
    zones = {"selected area": selected, "stations 0.5-1 m": selected & (stations < 1.0)}
    section, stats = thickness_section(
        cells.centres, thickness, cells.areas, target_m=TARGET_M, grid_index=index, zones=zones,
        title="Layer measured by scanning before and after", prefix="scanned", include_plotlyjs=False,
    )  # fmt: skip
    assert stats["selected area"].within_share == 1.0 and stats["selected area"].under_area_m2 == 0.0
    report = write_report(result, tmp_path / "report.html", sections=(section,)).read_text(encoding="utf-8")
    write_thickness_html(
        tmp_path / "thickness.html", cells.centres, thickness, cells.areas, target_m=TARGET_M,
        grid_index=index, zones=zones,
    )  # fmt: skip
    layer = (tmp_path / "thickness.html").read_text(encoding="utf-8")
    in_report, in_layer = figures(report), figures(layer)
    scale = thickness_color_scale(TARGET_M)
    expected = [list(stop) for stop in scale.colorscale]
    for page_figures, prefix in ((in_report, "scanned"), (in_layer, "thickness")):
        heat = page_figures[f"{prefix}-unrolled"][0][0]
        marker = page_figures[f"{prefix}-3d"][0][0]["marker"]
        assert heat["colorscale"] == expected and (heat["zmin"], heat["zmax"]) == (0.0, 160.0)
        assert marker["colorscale"] == expected and (marker["cmin"], marker["cmax"]) == (0.0, 160.0)
        assert heat["colorbar"]["tickvals"] == pytest.approx([0.0, 68.0, 80.0, 92.0, 160.0])
        traces = page_figures[f"{prefix}-unrolled"][0]
        # the thin margin is not coloured as under-sprayed: it is grey, and the area outlined
        z = np.asarray(traces[0]["z"], dtype=float)[index[:, 1], index[:, 0]]
        assert np.isnan(z[~selected]).all() and np.allclose(z[selected], 80.0)
        margin = by_name(traces, MARGIN_LABEL)
        assert (np.asarray(margin["z"], dtype=float)[index[~selected, 1], index[~selected, 0]] == 0).all()
        outline = by_name(traces, "selected area")
        xs = [v for v in outline["x"] if v is not None]
        assert outline["mode"] == "lines" and (min(xs), max(xs)) == (pytest.approx(0.5), pytest.approx(1.5))
    assert "within +-15 % [% of area]" in report and "within +-15 % [% of area]" in layer
    assert ZONE_TABLE_CSS in layer[: layer.index("<body>")]
    other = thickness_color_scale(0.12)
    assert other.high_mm == pytest.approx(240.0) and other.colorscale == scale.colorscale  # same shape
