"""Thickness colour maps: no-data cells stay NaN (never 0), one colour scale per target
(0 to 2 target, the tolerance band flat), margin cells grey and outlined off, and the HTML
page holds both plots and the styled zone statistics."""

from __future__ import annotations

import itertools
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.io import unrolled_figure, wall_figure_3d, write_thickness_html
from sprayarm.io.thickness_map import (
    BAND_COLOR,
    MARGIN_LABEL,
    ZONE_TABLE_CSS,
    statistics_table,
    thickness_color_scale,
)
from sprayarm.spray.cells import WallCells, cylinder_patch
from sprayarm.spray.thickness import zone_statistics

TARGET_M = 0.1


def wall_and_thickness() -> tuple[WallCells, np.ndarray]:
    cells = cylinder_patch(radius_m=5.0, length_m=3.0, arc_from_rad=0.3, arc_to_rad=2.8, cell_m=0.25)
    rng = np.random.default_rng(3)
    thickness = rng.uniform(0.06, 0.13, cells.count)
    thickness[[0, 7, 40]] = np.nan
    return cells, thickness


def test_unrolled_heatmap_keeps_no_data_as_nan_and_centres_the_scale() -> None:
    cells, thickness = wall_and_thickness()
    figure = unrolled_figure(cells.centres, thickness, target_m=TARGET_M, grid_index=cells.grid_index)
    heat, gap = figure.data[0], figure.data[1]
    grid = np.asarray(heat.z, dtype=float)
    index = cells.grid_index
    for cell in (0, 7, 40):
        assert math.isnan(grid[index[cell, 1], index[cell, 0]])  # not 0
        assert np.asarray(gap.z, dtype=float)[index[cell, 1], index[cell, 0]] == 0.0
    assert np.isnan(np.asarray(gap.z, dtype=float)).sum() == grid.size - 3
    assert np.allclose(grid[index[1, 1], index[1, 0]], thickness[1] * 1000)
    assert (heat.zmin, heat.zmax) == (0.0, pytest.approx(200.0))  # the target in the middle
    assert gap.name == "no data"
    arc = np.asarray(heat.y, dtype=float)  # arc length along the profile: R dphi per step
    assert np.allclose(np.diff(arc), np.diff(arc)[0], rtol=1e-9)
    assert arc[-1] == pytest.approx(5.0 * 2 * math.sin((2.5 / len(arc)) / 2) * (len(arc) - 1), rel=1e-9)


def test_unrolled_scatter_without_grid_and_3d_view() -> None:
    cells, thickness = wall_and_thickness()
    for figure in (
        unrolled_figure(cells.centres, thickness, target_m=TARGET_M),
        wall_figure_3d(cells.centres, thickness, target_m=TARGET_M),
    ):
        main, gap = figure.data[0], figure.data[1]
        colors = np.asarray(main.marker.color, dtype=float)
        assert (main.marker.cmin, main.marker.cmax) == (0.0, pytest.approx(200.0))
        assert gap.name == "no data" and len(gap.x) == 3
        assert not np.any(colors == 0.0)
    colors_2d = np.asarray(unrolled_figure(cells.centres, thickness, target_m=TARGET_M).data[0].marker.color)
    assert np.isnan(colors_2d.astype(float)[[0, 7, 40]]).all()


def test_write_thickness_html(tmp_path: Path) -> None:
    cells, thickness = wall_and_thickness()
    stations = cells.stations()
    stats = write_thickness_html(
        tmp_path / "t.html",
        cells.centres,
        thickness,
        cells.areas,
        target_m=TARGET_M,
        grid_index=cells.grid_index,
        zones={"first metre": stations < 1.0, "rest": stations >= 1.0},
    )
    page = (tmp_path / "t.html").read_text()
    assert 'id="thickness-unrolled"' in page and 'id="thickness-3d"' in page
    assert "zone-statistics" in page and "first metre" in page and "no data" in page
    assert stats["first metre"].no_data_cells + stats["rest"].no_data_cells == 3
    assert stats["rest"].cells + stats["first metre"].cells == cells.count - 3


def test_bad_input_is_refused() -> None:
    with pytest.raises(InputError, match="target_m"):
        unrolled_figure(np.zeros((2, 3)), np.zeros(2), target_m=0.0)
    with pytest.raises(InputError, match="infinite"):
        wall_figure_3d(np.zeros((2, 3)), np.array([0.1, np.inf]), target_m=0.1)
    with pytest.raises(InputError, match="one per cell"):
        wall_figure_3d(np.zeros((2, 3)), np.zeros(3), target_m=0.1)
    with pytest.raises(InputError, match="selected"):
        unrolled_figure(np.zeros((2, 3)), np.zeros(2), target_m=0.1, selected=np.ones(3, dtype=bool))
    with pytest.raises(InputError, match="selected"):
        wall_figure_3d(np.zeros((2, 3)), np.zeros(2), target_m=0.1, selected=[0, 5])
    with pytest.raises(InputError, match="tolerance"):
        thickness_color_scale(0.1, tolerance=1.5)


def rgb(text: str) -> np.ndarray:
    match = re.fullmatch(r"rgb\((\d+),(\d+),(\d+)\)", text.replace(" ", ""))
    assert match, text
    return np.array([float(v) for v in match.groups()])


def color_at(colorscale: list[list[object]] | tuple[tuple[float, str], ...], position: float) -> np.ndarray:
    """The colour plotly draws at `position` in [0, 1]: linear between the stops around it
    (never called on a stop where two coincide)."""
    stops = [(float(p), rgb(str(c))) for p, c in colorscale]  # type: ignore[arg-type]
    for (p0, c0), (p1, c1) in itertools.pairwise(stops):
        if p0 <= position <= p1 and p1 > p0:
            return c0 + (c1 - c0) * (position - p0) / (p1 - p0)
    raise AssertionError(f"{position} outside the scale")


@pytest.mark.parametrize(("target_m", "tolerance"), [(0.1, 0.15), (0.05, 0.15), (0.2, 0.1)])
def test_one_color_scale_per_target_from_0_to_twice_the_target_with_the_band_flat(
    target_m: float, tolerance: float
) -> None:
    scale = thickness_color_scale(target_m, tolerance=tolerance)
    target_mm = target_m * 1000
    assert (scale.low_mm, scale.high_mm) == (0.0, pytest.approx(2 * target_mm))
    positions = [p for p, _ in scale.colorscale]
    assert positions[0] == 0.0 and positions[-1] == 1.0 and positions == sorted(positions)

    def at(thickness_mm: float) -> np.ndarray:
        return color_at(scale.colorscale, (thickness_mm - scale.low_mm) / (scale.high_mm - scale.low_mm))

    band = rgb(BAND_COLOR)
    for inside in (1 - tolerance + 0.01, 1.0, 1 + tolerance - 0.01):
        assert np.array_equal(at(inside * target_mm), band)  # flat over the band
    under, over = at((1 - tolerance - 0.01) * target_mm), at((1 + tolerance + 0.01) * target_mm)
    assert under[0] > under[2] + 60 and over[2] > over[0] + 60  # red below, blue above: the edges show
    assert np.abs(under - band).max() > 60 and np.abs(over - band).max() > 60
    assert at(0.01 * target_mm).sum() < under.sum() and at(1.99 * target_mm).sum() < over.sum()  # darker out
    assert scale.tick_values_mm == pytest.approx(
        (0.0, (1 - tolerance) * target_mm, target_mm, (1 + tolerance) * target_mm, 2 * target_mm)
    )
    assert scale == thickness_color_scale(target_m, tolerance=tolerance)
    heat = unrolled_figure(np.zeros((1, 3)), [target_m], target_m=target_m, grid_index=[[0, 0]],
                           tolerance=tolerance).data[0]  # fmt: skip
    assert [list(stop) for stop in heat.colorscale] == [list(stop) for stop in scale.colorscale]


def selected_area(cells: WallCells) -> np.ndarray:
    """An L-shaped selection inside the patch: stations 0.5-2.5 m, arc steps 2-6, without
    the corner cell (station 2.25-2.5 m, arc step 6)."""
    index = cells.grid_index
    assert index is not None
    stations = cells.stations()
    mask = (stations >= 0.5) & (stations < 2.5) & (index[:, 1] >= 2) & (index[:, 1] <= 6)
    return mask & ~((stations >= 2.25) & (index[:, 1] == 6))


def test_margin_cells_are_grey_outlined_and_left_out_of_the_statistics(tmp_path: Path) -> None:
    cells, _ = wall_and_thickness()
    index = cells.grid_index
    assert index is not None
    selected = selected_area(cells)
    thickness = np.where(selected, TARGET_M, 0.02)  # a 100 % result in a thin margin
    hole = int(np.flatnonzero(selected)[3])
    thickness[hole] = np.nan
    figure = unrolled_figure(cells.centres, thickness, target_m=TARGET_M, grid_index=index, selected=selected)
    heat, gap, margin, outline = figure.data
    grid = np.asarray(heat.z, dtype=float)
    at_cells = grid[index[:, 1], index[:, 0]]
    assert np.isnan(at_cells[~selected]).all()  # the thin margin is not coloured at all
    assert np.allclose(np.delete(at_cells[selected], 3), 100.0)
    assert np.asarray(gap.z, dtype=float)[index[hole, 1], index[hole, 0]] == 0.0
    margin_z = np.asarray(margin.z, dtype=float)[index[:, 1], index[:, 0]]
    assert margin.name == MARGIN_LABEL and margin.showscale is False
    assert (margin_z[~selected] == 0.0).all() and np.isnan(margin_z[selected]).all()
    for _, color in margin.colorscale:
        red, green, blue = rgb(color)
        assert red == green == blue  # grey, not a thickness colour
    assert np.asarray(margin.text, dtype=object)[index[0, 1], index[0, 0]] == "20.0 mm"

    # the outline: on the brick edges, as long as the selection's boundary counted cell by cell
    assert outline.name == "selected area" and outline.mode == "lines"
    dx, dy = float(np.diff(heat.x)[0]), float(np.diff(heat.y)[0])
    inside = np.zeros((int(index[:, 1].max()) + 1, int(index[:, 0].max()) + 1), dtype=bool)
    inside[index[selected, 1], index[selected, 0]] = True
    boundary = 0.0
    for row, column in zip(*np.nonzero(inside), strict=True):
        for d_row, d_column, length in ((1, 0, dx), (-1, 0, dx), (0, 1, dy), (0, -1, dy)):
            r, c = row + d_row, column + d_column
            if not (0 <= r < inside.shape[0] and 0 <= c < inside.shape[1] and inside[r, c]):
                boundary += length
    xs, ys = list(outline.x), list(outline.y)
    drawn = sum(
        math.hypot(xs[k + 1] - xs[k], ys[k + 1] - ys[k])
        for k in range(len(xs) - 1)
        if xs[k] is not None and xs[k + 1] is not None
    )
    assert drawn == pytest.approx(boundary, rel=1e-9)
    x_edges = np.concatenate([heat.x - dx / 2, [heat.x[-1] + dx / 2]])
    assert all(np.isclose(x_edges, x).any() for x in xs if x is not None)
    assert min(x for x in xs if x is not None) == pytest.approx(0.5)
    assert max(x for x in xs if x is not None) == pytest.approx(2.5)

    view = wall_figure_3d(cells.centres, thickness, target_m=TARGET_M, selected=selected)
    assert len(view.data[0].x) == selected.sum() - 1 and len(view.data[1].x) == 1
    assert view.data[2].name == MARGIN_LABEL and len(view.data[2].x) == (~selected).sum()

    stats = write_thickness_html(
        tmp_path / "t.html", cells.centres, thickness, cells.areas, target_m=TARGET_M,
        grid_index=index, selected=selected,
    )  # fmt: skip
    assert list(stats) == ["selected area"]
    area = stats["selected area"]
    assert area.within_share == 1.0 and area.under_area_m2 == 0.0
    assert area.cells == selected.sum() - 1 and area.no_data_cells == 1
    # zones reaching into the margin count their selected cells only; without `selected`
    # the union of the zones is the selected area
    everything = np.ones(cells.count, dtype=bool)
    cut = write_thickness_html(
        tmp_path / "u.html", cells.centres, thickness, cells.areas, target_m=TARGET_M,
        grid_index=index, zones={"all": everything}, selected=selected,
    )  # fmt: skip
    assert cut["all"] == area
    union = write_thickness_html(
        tmp_path / "v.html", cells.centres, thickness, cells.areas, target_m=TARGET_M,
        grid_index=index, zones={"a": selected & (cells.stations() < 1.5), "b": np.flatnonzero(selected)},
    )  # fmt: skip
    assert union["b"] == area and "outside the selected area" in (tmp_path / "v.html").read_text()


class TableReader(HTMLParser):
    """The header cells and the body rows of the zone-statistics table."""

    def __init__(self) -> None:
        super().__init__()
        self.headers: list[str] = []
        self.rows: list[list[str]] = []
        self._cell: str | None = None
        self._in_table = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "table" and ("class", "zone-statistics") in attrs:
            self._in_table = True
        elif self._in_table and tag == "tr":
            self.rows.append([])
        elif self._in_table and tag in ("th", "td"):
            self._cell = ""

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell += data

    def handle_endtag(self, tag: str) -> None:
        if tag == "table":
            self._in_table = False
        elif tag == "th" and self._cell is not None:
            self.headers.append(self._cell)
            self._cell = None
        elif tag == "td" and self._cell is not None:
            self.rows[-1].append(self._cell)
            self._cell = None


def test_zone_table_states_the_band_and_units_and_is_styled(tmp_path: Path) -> None:
    cells, thickness = wall_and_thickness()
    for tolerance, band in ((0.15, "within +-15 %"), (0.1, "within +-10 %")):
        write_thickness_html(
            tmp_path / "t.html", cells.centres, thickness, cells.areas, target_m=TARGET_M,
            grid_index=cells.grid_index, zones={"first metre": cells.stations() < 1.0}, tolerance=tolerance,
        )  # fmt: skip
        page = (tmp_path / "t.html").read_text()
        reader = TableReader()
        reader.feed(page)
        assert reader.headers[0] == "zone" and any(h.startswith(band) for h in reader.headers)
        assert all(re.search(r"\[[^]]+\]$", h) for h in reader.headers[1:])  # every number has a unit
        body = [row for row in reader.rows if row]
        assert [row[0] for row in body] == ["first metre"]
        assert all(float(cell) >= 0 for cell in body[0][1:])
        head = page[: page.index("<body>")]
        assert ZONE_TABLE_CSS in head
        for rule in ("td{text-align:right", "border:1px solid", "th{background"):
            assert rule in ZONE_TABLE_CSS
    stats = {
        "a": zone_statistics(thickness, cells.areas, target_m=TARGET_M, tolerance=0.1),
        "b": zone_statistics(thickness, cells.areas, target_m=TARGET_M, tolerance=0.15),
    }
    with pytest.raises(InputError, match="tolerances"):
        statistics_table(stats)
