"""Thickness colour maps: no-data cells stay NaN (never 0), the scale is centred on the
target, and the HTML page holds both plots and the zone statistics."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sprayarm.errors import InputError
from sprayarm.io import unrolled_figure, wall_figure_3d, write_thickness_html
from sprayarm.spray.cells import WallCells, cylinder_patch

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
    assert heat.zmid == pytest.approx(100.0)
    assert (heat.zmin + heat.zmax) / 2 == pytest.approx(100.0)
    assert heat.zmax >= np.nanmax(thickness) * 1000 and heat.zmin <= np.nanmin(thickness) * 1000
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
        assert main.marker.cmid == pytest.approx(100.0)
        assert (main.marker.cmin + main.marker.cmax) / 2 == pytest.approx(100.0)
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
