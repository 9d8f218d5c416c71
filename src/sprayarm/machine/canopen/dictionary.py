"""Object dictionaries of the bus nodes, read from their EDS files, and the PDO layouts.

`load_dictionary(path, node_id, kind)` reads an EDS file with canopen's reader after a
check of its own that names the file and the object of any problem (canopen's reader
would raise a bare KeyError or ValueError), then checks that every object the profile
needs (`REQUIRED[kind]`) is there with the right data type. `pdo_layout` turns a PDO's
communication and mapping objects into a `PdoLayout`: the COB-ID, the transmission type
and a `struct` format, so that both ends of the bus pack and unpack a PDO in one call.
"""

from __future__ import annotations

import configparser
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import canopen
from canopen import objectdictionary as od
from canopen.objectdictionary import datatypes

from sprayarm.errors import InputError
from sprayarm.robot.model import descriptions_dir

NodeKind = Literal["valve", "encoder", "pump"]
#: the shipped EDS files of the sc30's nodes (in descriptions/sc30/)
EDS_NAMES: dict[NodeKind, str] = {
    "valve": "sc30_valve.eds", "encoder": "sc30_encoder.eds", "pump": "sc30_pump.eds",
}  # fmt: skip

#: (index, subindex) -> (name, data type) each node kind needs
REQUIRED: dict[NodeKind, dict[tuple[int, int], tuple[str, int]]] = {
    "valve": {
        (0x1000, 0): ("device type", datatypes.UNSIGNED32),
        (0x1017, 0): ("producer heartbeat time", datatypes.UNSIGNED16),
        (0x1400, 1): ("RPDO1 COB-ID", datatypes.UNSIGNED32),
        (0x1400, 2): ("RPDO1 transmission type", datatypes.UNSIGNED8),
        (0x1400, 5): ("RPDO1 event timer (deadline)", datatypes.UNSIGNED16),
        (0x1800, 1): ("TPDO1 COB-ID", datatypes.UNSIGNED32),
        (0x1800, 2): ("TPDO1 transmission type", datatypes.UNSIGNED8),
        (0x6040, 0): ("control word", datatypes.UNSIGNED16),
        (0x6041, 0): ("status word", datatypes.UNSIGNED16),
        (0x6042, 0): ("device mode", datatypes.INTEGER8),
        (0x6300, 1): ("spool position set-point", datatypes.INTEGER16),
        (0x6301, 1): ("spool position actual value", datatypes.INTEGER16),
    },
    "encoder": {
        (0x1000, 0): ("device type", datatypes.UNSIGNED32),
        (0x1017, 0): ("producer heartbeat time", datatypes.UNSIGNED16),
        (0x1800, 1): ("TPDO1 COB-ID", datatypes.UNSIGNED32),
        (0x1800, 2): ("TPDO1 transmission type", datatypes.UNSIGNED8),
        (0x6004, 0): ("position value", datatypes.INTEGER32),
        (0x6030, 1): ("speed value", datatypes.INTEGER16),
        (0x6500, 0): ("operating status", datatypes.UNSIGNED16),
        (0x6503, 0): ("alarms", datatypes.UNSIGNED16),
    },
    "pump": {  # CiA 404 analog inputs: the pump's pressure [bar] and flow [L/min]
        (0x1000, 0): ("device type", datatypes.UNSIGNED32),
        (0x1017, 0): ("producer heartbeat time", datatypes.UNSIGNED16),
        (0x1800, 1): ("TPDO1 COB-ID", datatypes.UNSIGNED32),
        (0x1800, 2): ("TPDO1 transmission type", datatypes.UNSIGNED8),
        (0x6130, 1): ("AI input process value: pump pressure", datatypes.REAL32),
        (0x6130, 2): ("AI input process value: pump flow", datatypes.REAL32),
    },
}
#: the PDO each node kind needs: (direction, number 1..4, the objects it must carry in order)
REQUIRED_PDOS: dict[NodeKind, tuple[tuple[str, int, tuple[tuple[int, int], ...]], ...]] = {
    "valve": (("rx", 1, ((0x6040, 0), (0x6300, 1))), ("tx", 1, ((0x6041, 0), (0x6301, 1)))),
    "encoder": (("tx", 1, ((0x6004, 0), (0x6030, 1), (0x6503, 0))),),
    "pump": (("tx", 1, ((0x6130, 1), (0x6130, 2))),),
}

_STRUCT = {
    datatypes.BOOLEAN: "?",
    datatypes.INTEGER8: "b",
    datatypes.UNSIGNED8: "B",
    datatypes.INTEGER16: "h",
    datatypes.UNSIGNED16: "H",
    datatypes.INTEGER32: "i",
    datatypes.UNSIGNED32: "I",
    datatypes.REAL32: "f",
}
_ACCESS = {"ro", "wo", "rw", "rwr", "rww", "const"}
_INDEX = re.compile(r"^([0-9A-Fa-f]{4})$")
_SUB = re.compile(r"^([0-9A-Fa-f]{4})[Ss]ub([0-9A-Fa-f]+)$")


@dataclass(frozen=True)
class PdoLayout:
    """One PDO: its COB-ID, transmission type (0-240 synchronous, 254/255 event-driven),
    event timer [ms] (on an RPDO: its deadline) and the mapped objects packed by `fmt`."""

    cob_id: int
    transmission_type: int
    event_timer_ms: int
    objects: tuple[tuple[int, int], ...]  # (index, subindex) in the order of the frame
    fmt: str  # struct format, little-endian

    @property
    def synchronous(self) -> bool:
        """True when the PDO is sent or applied at the SYNC (transmission type 0-240)."""
        return self.transmission_type <= 240

    @property
    def size(self) -> int:
        """Length of the frame's data [bytes]."""
        return struct.calcsize(self.fmt)


def shipped_eds(kind: NodeKind) -> Path:
    """The EDS file of the sc30's node of `kind`."""
    return descriptions_dir() / "sc30" / EDS_NAMES[kind]


def _object_name(section: str) -> str:
    match = _SUB.match(section)
    if match:
        return f"0x{int(match.group(1), 16):04X} sub {int(match.group(2), 16)}"
    return f"0x{int(section, 16):04X}"


def _integer(text: str) -> int:
    value = text.replace(" ", "").upper()
    if "$NODEID" in value:
        value = re.sub(r"\+?\$NODEID\+?", "", value) or "0"
    return int(value, 0)


def _check_sections(path: Path) -> None:
    """Parse the EDS as INI and check every object section; raises InputError naming the
    file and the object."""
    parser = configparser.RawConfigParser(inline_comment_prefixes=(";",), strict=True)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    try:
        with path.open(encoding="utf-8", errors="strict") as file:
            parser.read_file(file)
    except OSError as err:
        raise InputError(f"{path}: cannot read the EDS file: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: the EDS file is not text (byte {err.start})") from err
    except configparser.Error as err:
        raise InputError(f"{path}: not a valid EDS (INI) file: {err.message}") from err
    for section in parser.sections():
        if not (_INDEX.match(section) or _SUB.match(section)):
            continue
        where = f"{path}: object {_object_name(section)} [{section}]"
        sub = _SUB.match(section)
        if sub and not parser.has_section(sub.group(1).upper()) and not parser.has_section(sub.group(1)):
            raise InputError(f"{where}: sub-object without its object section [{sub.group(1)}]")
        if not parser.has_option(section, "ParameterName"):
            raise InputError(f"{where}: ParameterName is missing")
        object_type = parser.get(section, "ObjectType", fallback="0x7")
        try:
            kind = int(object_type, 0)
        except ValueError:
            raise InputError(f"{where}: ObjectType {object_type!r} is not a number") from None
        if kind not in (0x2, 0x7, 0x8, 0x9):
            raise InputError(f"{where}: ObjectType {object_type!r} is not valid; expected 0x7, 0x8 or 0x9")
        if kind in (0x8, 0x9):
            continue
        data_type = parser.get(section, "DataType", fallback=None)
        if data_type is None:
            raise InputError(f"{where}: DataType is missing")
        try:
            data_type_code = int(data_type, 0)
        except ValueError:
            raise InputError(f"{where}: DataType {data_type!r} is not a number") from None
        access = parser.get(section, "AccessType", fallback=None)
        if access is None or access.lower() not in _ACCESS:
            raise InputError(
                f"{where}: AccessType {access!r} is not valid; expected one of {', '.join(sorted(_ACCESS))}"
            )
        for option in ("DefaultValue", "ParameterValue", "LowLimit", "HighLimit"):
            text = parser.get(section, option, fallback=None)
            if text is None or not text.strip() or data_type_code not in _STRUCT:
                continue
            try:
                if data_type_code == datatypes.REAL32:
                    float(text)
                else:
                    _integer(text)
            except ValueError:
                raise InputError(f"{where}: {option} {text!r} is not a number") from None


def load_dictionary(path: str | Path, node_id: int, kind: NodeKind) -> od.ObjectDictionary:
    """The object dictionary of node `node_id` (1-127) of `kind` from the EDS at `path`.

    Raises InputError naming the file and the object: unreadable or malformed file, an
    object with a missing or invalid entry, a required object missing or of the wrong type,
    a PDO whose mapping does not carry what the profile needs."""
    file = Path(path)
    if kind not in REQUIRED:
        raise InputError(f"node kind {kind!r} is not valid; expected one of {', '.join(REQUIRED)}")
    if isinstance(node_id, bool) or not isinstance(node_id, int) or not 1 <= node_id <= 127:
        raise InputError(f"{file}: node id {node_id!r} is not valid; expected 1 to 127")
    _check_sections(file)
    try:
        dictionary = canopen.import_od(str(file), node_id)
    except (KeyError, ValueError, configparser.Error) as err:
        raise InputError(f"{file}: the EDS reader refused the file: {err}") from err
    for (index, subindex), (name, data_type) in REQUIRED[kind].items():
        entry = _find(dictionary, index, subindex)
        where = f"{file}: object 0x{index:04X} sub {subindex} ({name})"
        if entry is None:
            raise InputError(f"{where} is missing; a {kind} node needs it")
        if entry.data_type != data_type:
            raise InputError(
                f"{where}: data type 0x{entry.data_type:04X} is not valid; expected 0x{data_type:04X}"
            )
    for direction, number, objects in REQUIRED_PDOS[kind]:
        layout = pdo_layout(dictionary, direction, number, file=file)
        if layout.objects[: len(objects)] != objects:
            mapped = ", ".join(f"0x{i:04X} sub {s}" for i, s in layout.objects) or "nothing"
            needed = ", ".join(f"0x{i:04X} sub {s}" for i, s in objects)
            raise InputError(
                f"{file}: object 0x{_mapping_index(direction, number):04X} ({direction.upper()}PDO{number} "
                f"mapping) maps {mapped}; a {kind} node must map {needed}"
            )
    return dictionary


def _find(dictionary: od.ObjectDictionary, index: int, subindex: int) -> od.ODVariable | None:
    if index not in dictionary:
        return None
    entry = dictionary[index]
    if isinstance(entry, od.ODVariable):
        return entry if subindex == 0 else None
    if subindex not in entry:
        return None
    member = entry[subindex]
    return member if isinstance(member, od.ODVariable) else None


def _mapping_index(direction: str, number: int) -> int:
    return (0x1600 if direction == "rx" else 0x1A00) + number - 1


def _value(variable: od.ODVariable) -> int:
    value = variable.value if variable.value is not None else variable.default
    return int(value) if value is not None else 0


def pdo_layout(dictionary: od.ObjectDictionary, direction: str, number: int, *, file: object) -> PdoLayout:
    """The layout of RPDO (`direction` "rx") or TPDO ("tx") `number` (1-4) from its
    communication (0x1400/0x1800 + number - 1) and mapping (0x1600/0x1A00 + ...) objects."""
    comm_index = (0x1400 if direction == "rx" else 0x1800) + number - 1
    map_index = _mapping_index(direction, number)
    for index in (comm_index, map_index):
        if index not in dictionary:
            raise InputError(f"{file}: object 0x{index:04X} ({direction.upper()}PDO{number}) is missing")
    comm = dictionary[comm_index]
    mapping = dictionary[map_index]
    if isinstance(comm, od.ODVariable) or isinstance(mapping, od.ODVariable):
        raise InputError(f"{file}: objects 0x{comm_index:04X}/0x{map_index:04X} must be records")
    cob = _find(dictionary, comm_index, 1)
    kind = _find(dictionary, comm_index, 2)
    timer = _find(dictionary, comm_index, 5)
    count = _find(dictionary, map_index, 0)
    if cob is None or kind is None or count is None:
        raise InputError(f"{file}: object 0x{comm_index:04X}/0x{map_index:04X}: sub 0, 1 or 2 is missing")
    objects: list[tuple[int, int]] = []
    fmt = "<"
    bits = 0
    for sub in range(1, _value(count) + 1):
        entry = _find(dictionary, map_index, sub)
        if entry is None:
            raise InputError(f"{file}: object 0x{map_index:04X} sub {sub} (mapped object) is missing")
        word = _value(entry)
        index, subindex, length = word >> 16, (word >> 8) & 0xFF, word & 0xFF
        target = _find(dictionary, index, subindex)
        where = f"{file}: object 0x{map_index:04X} sub {sub} maps 0x{index:04X} sub {subindex}"
        if target is None:
            raise InputError(f"{where}, which is not in the dictionary")
        if not target.pdo_mappable:
            raise InputError(f"{where}, which is not PDO-mappable (PDOMapping=0)")
        if target.data_type not in _STRUCT or len(target) != length:
            raise InputError(f"{where} with {length} bits; the object has {len(target)} bits")
        objects.append((index, subindex))
        fmt += _STRUCT[target.data_type]
        bits += length
    if bits > 64:
        raise InputError(f"{file}: object 0x{map_index:04X} maps {bits} bits; a CAN frame holds 64")
    return PdoLayout(
        cob_id=_value(cob) & 0x7FF,
        transmission_type=_value(kind),
        event_timer_ms=_value(timer) if timer is not None else 0,
        objects=tuple(objects),
        fmt=fmt,
    )


def default_value(dictionary: od.ObjectDictionary, index: int, subindex: int = 0) -> int:
    """The default (or parameter) value of an integer object; InputError when it is missing."""
    entry = _find(dictionary, index, subindex)
    if entry is None:
        raise InputError(f"object 0x{index:04X} sub {subindex} is not in the dictionary")
    return _value(entry)
