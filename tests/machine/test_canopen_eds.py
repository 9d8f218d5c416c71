"""The EDS files of the sc30's nodes: read by canopen's EDS reader, checked by sprayarm's,
and malformed ones refused with an InputError naming the file and the object."""

from __future__ import annotations

import re
from pathlib import Path

import canopen
import pytest
from canopen.objectdictionary import datatypes

from sprayarm.errors import InputError
from sprayarm.machine.canopen.dictionary import NodeKind, load_dictionary, pdo_layout, shipped_eds


def test_the_valve_eds_as_canopen_reads_it() -> None:
    dictionary = canopen.import_od(str(shipped_eds("valve")), 0x10)
    assert dictionary[0x1000].default == 408  # CiA 408
    assert dictionary[0x1017].default == 50
    assert dictionary[0x6040].data_type == datatypes.UNSIGNED16
    assert dictionary[0x6041].data_type == datatypes.UNSIGNED16
    assert dictionary[0x6042].data_type == datatypes.INTEGER8
    assert dictionary[0x6300][1].data_type == datatypes.INTEGER16
    assert dictionary[0x6301][1].data_type == datatypes.INTEGER16
    assert dictionary[0x1400][1].default == 0x210  # $NODEID+0x200
    assert dictionary[0x1600][1].default == 0x60400010
    assert dictionary[0x1600][2].default == 0x63000110
    assert dictionary[0x1A00][1].default == 0x60410010


def test_the_encoder_eds_as_canopen_reads_it() -> None:
    dictionary = canopen.import_od(str(shipped_eds("encoder")), 0x20)
    assert dictionary[0x1000].default == 0x00020196  # CiA 406, multi-turn absolute rotary
    assert dictionary[0x6004].data_type == datatypes.INTEGER32
    assert dictionary[0x6030][1].data_type == datatypes.INTEGER16
    assert dictionary[0x6500].data_type == datatypes.UNSIGNED16
    assert dictionary[0x6503].data_type == datatypes.UNSIGNED16
    assert dictionary[0x1800][1].default == 0x1A0


def test_the_pump_eds_as_canopen_reads_it() -> None:
    """The pump controller: a CiA 404 measuring device, pressure and flow as REAL32 process
    values in TPDO1 at every SYNC."""
    dictionary = canopen.import_od(str(shipped_eds("pump")), 0x30)
    assert dictionary[0x1000].default == 404  # CiA 404
    assert dictionary[0x6130][1].data_type == datatypes.REAL32
    assert dictionary[0x6130][2].data_type == datatypes.REAL32
    assert dictionary[0x1800][1].default == 0x1B0
    layout = pdo_layout(load_dictionary(shipped_eds("pump"), 0x30, "pump"), "tx", 1, file="pump")
    assert (layout.cob_id, layout.fmt, layout.objects, layout.synchronous) == (
        0x1B0, "<ff", ((0x6130, 1), (0x6130, 2)), True,
    )  # fmt: skip


def test_pdo_layouts_of_the_shipped_files() -> None:
    valve = load_dictionary(shipped_eds("valve"), 0x13, "valve")
    rx = pdo_layout(valve, "rx", 1, file="valve")
    tx = pdo_layout(valve, "tx", 1, file="valve")
    assert (rx.cob_id, rx.fmt, rx.objects, rx.transmission_type) == (
        0x213,
        "<Hh",
        ((0x6040, 0), (0x6300, 1)),
        1,
    )
    assert rx.synchronous and rx.event_timer_ms == 20
    assert (tx.cob_id, tx.fmt, tx.objects) == (0x193, "<Hh", ((0x6041, 0), (0x6301, 1)))
    encoder = load_dictionary(shipped_eds("encoder"), 0x25, "encoder")
    etx = pdo_layout(encoder, "tx", 1, file="encoder")
    assert (etx.cob_id, etx.fmt, etx.size) == (0x1A5, "<ihH", 8)
    assert etx.objects == ((0x6004, 0), (0x6030, 1), (0x6503, 0))


def _section(text: str, name: str) -> str:
    match = re.search(rf"^\[{name}\]\n(?:[^\[\n].*\n|\n)*", text, flags=re.M)
    assert match is not None, name
    return match.group(0)


def _edit(text: str, section: str | None, old: str, new: str) -> str:
    """Replace `old` by `new` in one section (None: anywhere); old "" drops the section."""
    if section is None:
        return text.replace(old, new)
    body = _section(text, section)
    return text.replace(body, body.replace(old, new) if old else "")


CASES = [
    ("valve", "6300sub1", "DataType=0x0003\n", "", r"object 0x6300 sub 1 \[6300sub1\]: DataType is missing"),
    ("valve", "1017", "=50", "=fifty", r"object 0x1017 \[1017\]: DefaultValue 'fifty' is not a number"),
    ("valve", "6041", "", "", r"object 0x6041 sub 0 \(status word\) is missing"),
    (
        "valve", "6300sub1", "DataType=0x0003", "DataType=0x0005",
        r"object 0x6300 sub 1 \(spool position set-point\): data type 0x0005 is not valid; expected 0x0003",
    ),
    ("valve", None, "=0x63010110", "=0x63020110", r"0x1A00 sub 2 maps 0x6302 sub 1, which is not in"),
    (
        "valve", "1600sub1", "0x60400010", "0x63000110",
        r"object 0x1600 \(RXPDO1 mapping\) maps 0x6300 sub 1, 0x6300 sub 1; a valve node must map",
    ),
    ("valve", "6040", "PDOMapping=1", "PDOMapping=0", r"maps 0x6040 sub 0, which is not PDO-mappable"),
    ("valve", "6041", "=ro", "=sometimes", r"object 0x6041 \[6041\]: AccessType 'sometimes' is not valid"),
    ("valve", None, "[6042]", "[1000]", r"not a valid EDS \(INI\) file: .*1000"),
    ("encoder", "6030", "", "", r"0x6030 sub 0 \[6030sub0\]: sub-object without its object section \[6030\]"),
    ("encoder", None, "=0x60040020", "=0x60040010", r"maps 0x6004 sub 0 with 16 bits; the object has 32"),
    ("encoder", None, "[FileInfo]", "not an EDS file at all\n[FileInfo]", r"not a valid EDS \(INI\) file"),
]  # fmt: skip


@pytest.mark.parametrize(("kind", "section", "old", "new", "message"), CASES)
def test_a_malformed_eds_names_the_file_and_the_object(
    tmp_path: Path, kind: NodeKind, section: str | None, old: str, new: str, message: str
) -> None:
    text = shipped_eds(kind).read_text()
    changed = _edit(text, section, old, new)
    assert changed != text, "the mutation did not apply"
    path = tmp_path / f"broken_{kind}.eds"
    path.write_text(changed)
    with pytest.raises(InputError, match=message) as caught:
        load_dictionary(path, 0x10, kind)
    assert str(path) in str(caught.value)


def test_a_missing_file_and_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.eds: cannot read the EDS file"):
        load_dictionary(tmp_path / "nope.eds", 0x10, "valve")
    with pytest.raises(InputError, match="node id 0 is not valid; expected 1 to 127"):
        load_dictionary(shipped_eds("valve"), 0, "valve")
    with pytest.raises(InputError, match="node kind 'boiler' is not valid"):
        load_dictionary(shipped_eds("valve"), 1, "boiler")  # type: ignore[arg-type]


def test_an_encoder_eds_is_not_a_valve() -> None:
    with pytest.raises(
        InputError, match=r"sc30_encoder\.eds: object 0x1400 sub 1 \(RPDO1 COB-ID\) is missing"
    ):
        load_dictionary(shipped_eds("encoder"), 0x10, "valve")
