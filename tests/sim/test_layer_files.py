"""The layer between two scan files (`sprayarm layer`): warnings for scans that cannot be
the before and after of one spraying, and files that lie about their points."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from sprayarm.errors import PointCloudError
from sprayarm.io import PointCloud, write_las
from sprayarm.sim.layer_files import measure_files
from sprayarm.spray.layer import Selection, layer_grid

AREA = Selection(7.0, 9.0, 0.6, 1.4)
GRID = layer_grid(AREA, cell_m=0.1, margin_m=0.2, centre_y_m=0.0, centre_z_m=2.2, radius_m=5.0)


def cylinder(radius_m: float, *, seed: int, angles: tuple[float, float] = (0.4, 1.6)) -> PointCloud:
    """A wall of radius_m about the axis (y 0, z 2.2 m), stations 6.5-9.5 m, points every
    20 mm along and about 4 mm across, 1 mm range noise."""
    rng = np.random.default_rng(seed)
    x, t = np.meshgrid(np.arange(6.5, 9.5, 0.02), np.arange(angles[0], angles[1], 0.004), indexing="ij")
    r = radius_m + rng.normal(0.0, 0.001, x.shape)
    return PointCloud(np.column_stack([x.ravel(), (r * np.sin(t)).ravel(), (2.2 + r * np.cos(t)).ravel()]))


@pytest.fixture(scope="module")
def scans(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("scans")
    files = {
        "before": folder / "before.las",
        "after": folder / "after.las",
        "after_part": folder / "after_part.las",
    }
    write_las(files["before"], cylinder(5.0, seed=1))
    write_las(files["after"], cylinder(4.9, seed=2))
    write_las(files["after_part"], cylinder(4.9, seed=3, angles=(1.05, 1.6)))  # 35 % of the area's angles
    return files


def test_scans_in_the_right_order_give_the_layer_and_no_warning(scans: dict[str, Path]) -> None:
    summary = measure_files(scans["before"], scans["after"], AREA, GRID, target_m=0.1).summary
    assert summary["layer"]["mean_mm"] == pytest.approx(100.0, abs=0.5)
    assert summary["warnings"] == []


def test_swapped_scans_are_warned_about_in_the_summary(scans: dict[str, Path]) -> None:
    summary = measure_files(scans["after"], scans["before"], AREA, GRID, target_m=0.1).summary
    assert summary["layer"]["mean_mm"] == pytest.approx(-100.0, abs=0.5)
    (warning,) = summary["warnings"]
    assert "are the scans before and after swapped?" in warning


def test_scans_that_hardly_overlap_are_warned_about(scans: dict[str, Path]) -> None:
    summary = measure_files(scans["before"], scans["after_part"], AREA, GRID, target_m=0.1).summary
    (warning,) = summary["warnings"]
    assert warning.startswith("the scans before and after overlap on 4")  # 0.35 / 0.8 of the angles
    assert summary["layer"]["no_data_area_m2"] > 0.5 * summary["zones"]["selected area"]["area_m2"]


def test_a_scan_whose_header_claims_fewer_points_is_refused(scans: dict[str, Path], tmp_path: Path) -> None:
    """A header claiming 1000 points of the file's 45 000: the layer used to come from
    those 1000 (a wrong layer and a large no-data area, exit 0); now the file is refused."""
    data = bytearray(scans["after"].read_bytes())
    struct.pack_into("<Q", data, 247, 1000)
    lying = tmp_path / "lying.las"
    lying.write_bytes(bytes(data))
    with pytest.raises(PointCloudError, match=r"lying\.las: the header announces 1000 points"):
        measure_files(scans["before"], lying, AREA, GRID, target_m=0.1)


def test_sprayarm_layer_prints_the_warnings_on_stderr(
    scans: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sprayarm.cli import main

    code = main([
        "layer", str(scans["after"]), str(scans["before"]), "--stations", "7 m..9 m",
        "--angles", "0.6 rad..1.4 rad", "--target", "100 mm", "--axis", "0 m", "2.2 m",
        "--out", str(tmp_path / "layer"),
    ])  # fmt: skip
    assert code == 0
    assert "warning: the layer is mostly negative" in capsys.readouterr().err
