"""The machine of a run: a site file's `machine:` section (backend, CAN interface, channel,
bit rate), checked with the line it is on, and --machine over it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sprayarm.errors import InputError
from sprayarm.machine import MachineSettings, settings
from sprayarm.runtime.parameters import site_machine
from sprayarm.runtime.session import run_headless

EXAMPLE = Path(__file__).resolve().parents[2] / "descriptions" / "sc30" / "site.yaml"


def site_with(tmp_path: Path, section: str) -> Path:
    """The example site file with `section` before its end marker."""
    text = EXAMPLE.read_text(encoding="utf-8")
    assert text.endswith("\n...\n")
    path = tmp_path / "site.yaml"
    path.write_text(text[: -len("...\n")] + section + "...\n", encoding="utf-8")
    return path


def test_a_site_file_without_the_section_is_the_sim_backend() -> None:
    assert site_machine(EXAMPLE) == MachineSettings()


@pytest.mark.parametrize(
    ("section", "expected"),
    [
        ("machine:\n  backend: canopen\n", MachineSettings("canopen")),
        ("machine:\n  backend: sim\n", MachineSettings()),
        (
            "machine:\n  can_interface: socketcan\n  can_channel: can0\n  can_bitrate: 500 kbit/s\n",
            MachineSettings("canopen", "socketcan", "can0", 500_000),
        ),
        (
            "machine:\n  backend: canopen\n  can_interface: kvaser\n  can_channel: 0\n"
            "  can_bitrate: 1 Mbit/s\n",
            MachineSettings("canopen", "kvaser", "0", 1_000_000),
        ),
        ("machine:\n  can_bitrate: 125000 bit/s\n", MachineSettings("canopen", can_bitrate_bps=125_000)),
    ],
)
def test_the_section_read(tmp_path: Path, section: str, expected: MachineSettings) -> None:
    assert site_machine(site_with(tmp_path, section)) == expected


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ("machine:\n  backend: plc\n", "line 23: machine.backend: 'plc' is not known; valid: sim, canopen"),
        (
            "machine:\n  can_interface: sockcan\n",
            "line 23: machine.can_interface: 'sockcan' is not a python-can",
        ),
        (
            "machine:\n  can_interface: socketcan\n",
            "machine.can_channel: missing; the 'socketcan' interface needs",
        ),
        (
            "machine:\n  backend: sim\n  can_channel: can0\n",
            "line 24: machine.can_channel: the sim backend has no bus",
        ),
        (
            "machine:\n  can_bitrate: 2 Mbit/s\n",
            "line 23: machine.can_bitrate: 2 Mbit/s is outside the valid range",
        ),
        (
            "machine:\n  can_bitrate: 500000\n",
            "machine.can_bitrate: 500000 is not a bit rate; valid: 10 kbit/s",
        ),
        ("machine:\n  can_bitrate: 0.5 bit/s\n", "machine.can_bitrate: 0.5 bit/s is outside the valid range"),
        ("machine:\n  speed: 3\n", "line 23: machine.speed: unknown key; valid: backend, can_interface"),
        ("machine:\n  backend: [canopen]\n", "machine.backend: expected a single value"),
        ("machine:\n  backend: canopen\n  backend: sim\n", "machine.backend: given twice"),
        ("machine: canopen\n", "machine: expected a mapping of keys"),
    ],
)
def test_a_bad_section_is_refused_with_its_line(tmp_path: Path, section: str, message: str) -> None:
    path = site_with(tmp_path, section)
    with pytest.raises(InputError, match="^" + str(path).replace(".", r"\.") + ": ") as refused:
        site_machine(path)
    assert message in str(refused.value)


def test_the_host_parameters_refuse_a_file_whose_section_is_bad(tmp_path: Path) -> None:
    from sprayarm import load_robot
    from sprayarm.hydraulics import load_hydraulics
    from sprayarm.runtime.parameters import HostParameters

    robot = load_robot()
    defaults = HostParameters.from_description(robot, load_hydraulics(robot))
    with pytest.raises(InputError, match=r"machine\.backend"):
        defaults.with_site_file(site_with(tmp_path, "machine:\n  backend: plc\n"))
    taken = defaults.with_site_file(site_with(tmp_path, "machine:\n  backend: canopen\n"))
    assert taken.number("stand_off_m") == pytest.approx(1.5)


def test_the_command_line_backend_over_the_site_file() -> None:
    bus = MachineSettings("canopen", "socketcan", "can0", 1_000_000)
    assert settings(None, bus) == bus  # the site's
    assert settings("canopen", bus) == bus  # the same backend: the site's bus
    assert settings("sim", bus) == MachineSettings()  # another backend: its defaults
    assert settings("canopen", MachineSettings()) == MachineSettings("canopen")
    assert settings(None) == MachineSettings()
    with pytest.raises(InputError, match="'plc' is not known"):
        settings("plc")


def test_a_session_takes_the_site_files_bus_and_its_load(tmp_path: Path) -> None:
    """`sprayarm demo --headless --site FILE`: the site's canopen machine at 250 Hz on a
    1 Mbit/s bus runs, and reports its bus load; at 500 Hz it does not fit and is refused
    before the session starts."""
    site = site_with(tmp_path, "machine:\n  backend: canopen\n  can_bitrate: 1 Mbit/s\n")
    with pytest.raises(InputError, match="does not fit the bus"):
        run_headless(1.0, tmp_path / "fast", site_file=site, period_s=0.002, paced=False)
    assert not (tmp_path / "fast" / "protocol.sqlite").exists()
    summary = run_headless(1.0, tmp_path / "run", site_file=site, period_s=0.004, paced=False)
    assert summary["machine"] == "canopen" and summary["fault"] is None
    assert summary["bus"]["bitrate_bps"] == 1_000_000
    assert summary["bus"]["bus_load"] == pytest.approx(0.7196, abs=1e-4)
    written = json.loads((tmp_path / "run" / "summary.json").read_text(encoding="utf-8"))
    assert written["bus"]["cycle_bits"] == 2790
