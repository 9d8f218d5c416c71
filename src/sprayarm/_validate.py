"""Input checks shared by the public API: shape and finiteness of arrays, numeric options,
and the reading of input files (text and YAML) with bounds on their size, nesting and
aliases. Messages name the argument, the value and what is valid."""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from sprayarm._memo import note_read
from sprayarm.errors import InputError


def _describe(array: NDArray[Any]) -> str:
    text = np.array2string(np.asarray(array), precision=6, threshold=12)
    return text if len(text) < 200 else text[:200] + "..."


def shorten(text: str, limit: int = 60) -> str:
    """text, shortened to about `limit` characters for a message."""
    if len(text) <= limit:
        return text
    return f"{text[: limit // 2]}...{text[-(limit // 4) :]} ({len(text)} characters)"


def shown(value: Any, limit: int = 60) -> str:
    """repr(value), shortened to about `limit` characters for a message."""
    try:
        text = repr(value)
    except RecursionError:
        text = f"<{type(value).__name__} nested too deeply to show>"
    if len(text) <= limit:
        return text
    return f"{text[: limit // 2]}...{text[-(limit // 4) :]} ({len(text)} characters)"


#: Largest magnitude accepted for a joint value or task coordinate: far beyond any arm,
#: small enough that the kinematics cannot overflow.
MAX_MAGNITUDE = 1e9


def _holds_bool(value: Any, depth: int = 0) -> bool:
    """True when a (nested) list or tuple holds a bool or a boolean array: NumPy would
    turn it into 1.0 or 0.0 beside numbers."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return bool(value.dtype.kind == "b")
    if isinstance(value, (list, tuple)) and depth < 3:
        return any(_holds_bool(item, depth + 1) for item in value)
    return False


def _real_array(name: str, value: Any) -> NDArray[np.float64]:
    """A writable, C-contiguous float64 copy or view of real numeric input. Booleans and
    masked entries are refused: True is not a joint value, and a mask would be ignored."""
    if isinstance(value, np.ma.MaskedArray):
        if np.ma.is_masked(value):
            masked = np.flatnonzero(np.ma.getmaskarray(value))[:10].tolist()
            raise InputError(
                f"{name}: a masked array with masked entries {masked} is not valid; expected plain"
                " numbers (fill or drop the masked entries first)"
            )
        value = np.ma.getdata(value)
    if _holds_bool(value):
        raise InputError(f"{name}: {shown(value, 120)} holds booleans; expected real numbers, not True/False")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError, OverflowError, RecursionError) as err:
        raise InputError(f"{name}: {shown(value, 120)} is not numeric ({err})") from None
    if raw.dtype.kind == "b":
        raise InputError(f"{name}: {shown(value, 120)} holds booleans; expected real numbers, not True/False")
    if raw.dtype.kind not in "iuf":
        raise InputError(f"{name}: values of type {raw.dtype} are not valid; expected real numbers")
    try:
        array = np.asarray(raw, dtype=np.float64, order="C")
    except (TypeError, ValueError, OverflowError) as err:  # pragma: no cover - caught above
        raise InputError(f"{name}: {shown(value, 120)} is not numeric ({err})") from None
    if type(array) is not np.ndarray:  # a subclass (np.matrix, ...): the plain array
        array = np.array(array, dtype=np.float64, order="C")
    if not array.flags.writeable:  # the kernels take writable arrays
        array = array.copy()
    return array


def vector(name: str, value: Any, length: int, *, what: str = "") -> NDArray[np.float64]:
    """A C-contiguous float64 vector of the given length with finite entries of magnitude
    at most MAX_MAGNITUDE."""
    if isinstance(value, (list, tuple)) and not _holds_bool(value):
        try:
            value = [float(v) if isinstance(v, int) else v for v in value]
        except OverflowError:
            raise InputError(f"{name}: an integer entry is too large for a float") from None
    array = _real_array(name, value)
    if array.shape != (length,):
        raise InputError(
            f"{name}: shape {array.shape} is not valid; expected ({length},){' ' + what if what else ''}"
        )
    bad = ~(np.abs(array) <= MAX_MAGNITUDE)
    if bad.any():
        raise InputError(
            f"{name}: entries {np.flatnonzero(bad).tolist()} are not finite or beyond +-{MAX_MAGNITUDE:g}"
            f" in {_describe(array)}; every entry must be a finite number"
        )
    return array


def matrix_rows(name: str, value: Any, width: int) -> NDArray[np.float64]:
    """A C-contiguous float64 array of shape (count, width) with finite entries of
    magnitude at most MAX_MAGNITUDE."""
    array = _real_array(name, value)
    if array.ndim != 2 or array.shape[1] != width:
        raise InputError(f"{name}: shape {array.shape} is not valid; expected (count, {width})")
    good = np.abs(array) <= MAX_MAGNITUDE
    if not good.all():
        rows = np.flatnonzero(~good.all(axis=1))
        raise InputError(
            f"{name}: rows {rows[:10].tolist()} hold values that are not finite or beyond +-{MAX_MAGNITUDE:g}"
        )
    return array


def real_number(
    name: str,
    value: Any,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    unit: str = "",
) -> float:
    """A finite real number (not a bool) in [low, high] ((low, high] with low_open).

    Raises InputError: "NAME: VALUE is not valid; expected ...".
    """
    expected = _range_text("a finite number", low, high, low_open, unit)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InputError(f"{name}: {shown(value)} is not valid; expected {expected}")
    try:
        number = float(value)
    except (OverflowError, ValueError, TypeError):
        raise InputError(f"{name}: {shown(value)} is not valid; expected {expected}") from None
    inside = (low < number if low_open else low <= number) and number <= high
    if not (math.isfinite(number) and inside):
        raise InputError(f"{name}: {shown(value)} is not valid; expected {expected}")
    return number


def whole_number(name: str, value: Any, *, low: int, high: int) -> int:
    """An int (or NumPy integer; not a bool, not a float) in [low, high]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name}: {shown(value)} is not valid; expected a whole number from {low} to {high}")
    number = int(value)
    if not low <= number <= high:
        raise InputError(f"{name}: {shown(value)} is not valid; expected a whole number from {low} to {high}")
    return number


def _range_text(what: str, low: float, high: float, low_open: bool, unit: str) -> str:
    suffix = f" {unit}" if unit else ""
    if low == -math.inf and high == math.inf:
        return what + (f" [{unit}]" if unit else "")
    if high == math.inf:
        return f"{what} {'>' if low_open else '>='} {low:g}{suffix}"
    if low == -math.inf:
        return f"{what} <= {high:g}{suffix}"
    if low_open:
        return f"{what} in ({low:g}, {high:g}]{suffix}"
    return f"{what} from {low:g} to {high:g}{suffix}"


# -- input files ---------------------------------------------------------------------------

#: Largest input file read [bytes]: a description, a scenario or a URDF is a few kB.
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Deepest nesting of lists and mappings accepted in a YAML file.
MAX_YAML_DEPTH = 64
#: Largest growth of a YAML document by its aliases (*name): the characters of the scalars
#: and one per node that the aliases repeat. Beyond it, an alias bomb.
MAX_ALIAS_EXPANSION = 100_000


#: Longest file path and file name accepted (the limits of Linux, macOS and Windows).
MAX_PATH_CHARACTERS = 4095
MAX_NAME_BYTES = 255


class FileReadError(InputError):
    """A file that cannot be read as text or as YAML: the 1-based `line` (0 when it is
    not known) and the `problem`. Each reader raises it again as its own error, naming
    the file."""

    def __init__(self, line: int, problem: str) -> None:
        self.line = line
        self.problem = problem
        super().__init__(f"line {line}: {problem}" if line else problem)


def check_path(value: Any, name: str = "path") -> Path:
    """A file path from str or os.PathLike; InputError for anything else or ''."""
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if isinstance(value, bytes):
        raise InputError(f"{name}: {shown(value)} is not valid; expected a str or pathlib.Path")
    if not isinstance(value, str):
        raise InputError(
            f"{name}: {shown(value)} of type {type(value).__name__} is not valid; expected a file path"
            " (str or pathlib.Path)"
        )
    if not value.strip():
        raise InputError(f"{name}: {value!r} is not valid; expected a file path")
    if "\0" in value:
        raise InputError(f"{name}: {shown(value)} holds a NUL character; expected a file path")
    if len(value) > MAX_PATH_CHARACTERS or any(
        len(part.encode("utf-8", "surrogateescape")) > MAX_NAME_BYTES for part in Path(value).parts
    ):
        raise InputError(
            f"{name}: {shown(value)} is not valid; expected a file path of at most"
            f" {MAX_PATH_CHARACTERS} characters, {MAX_NAME_BYTES} bytes a name"
        )
    return Path(value)


def read_bytes(path: Path) -> bytes:
    """The content of a file of at most MAX_FILE_BYTES. Raises FileReadError."""
    try:
        with open(path, "rb") as handle:
            data = handle.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise FileReadError(0, "does not exist") from None
    except IsADirectoryError:
        raise FileReadError(0, "is a directory; expected a file") from None
    except OSError as err:
        raise FileReadError(0, f"cannot be read ({err.strerror or err})") from None
    if len(data) > MAX_FILE_BYTES:
        raise FileReadError(
            0,
            f"is larger than {MAX_FILE_BYTES // (1024 * 1024)} MiB, the largest input file read;"
            " expected a text file of a few kB",
        )
    note_read(path, data)  # a dependency of the values a memo makes now (sprayarm._memo)
    return data


def read_text(path: Path) -> str:
    """The UTF-8 text of a file of at most MAX_FILE_BYTES. Raises FileReadError."""
    data = read_bytes(path)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        column = err.start - (data.rfind(b"\n", 0, err.start) + 1) + 1
        raise FileReadError(
            line,
            f"byte 0x{data[err.start]:02x} at column {column} is not valid; expected UTF-8 text"
            " (is it a binary file?)",
        ) from None


class BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses nesting deeper than MAX_YAML_DEPTH, an alias of
    a node inside that node (a recursive structure) and aliases that would grow the
    document by more than MAX_ALIAS_EXPANSION (an alias bomb)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._sizes: dict[int, int] = {}  # id(node) -> its size with aliases expanded
        self._expansion = 0

    def _mark(self) -> Any:
        event: yaml.Event = self.peek_event()  # type: ignore[no-untyped-call]
        return event.start_mark

    def compose_node(self, parent: yaml.Node | None, index: int) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            mark = self._mark()
            node = super().compose_node(parent, index)  # an undefined alias: ComposerError
            size = self._sizes.get(id(node))
            if node is None or size is None:
                raise yaml.composer.ComposerError(
                    None, None, "an alias inside the node it names (a recursive structure) is not valid", mark
                )
            self._expansion += size
            if self._expansion > MAX_ALIAS_EXPANSION:
                raise yaml.composer.ComposerError(
                    None,
                    None,
                    f"the aliases (*name) repeat more than {MAX_ALIAS_EXPANSION} characters of the"
                    " document; expected the values written out (an alias bomb?)",
                    mark,
                )
            return node
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise yaml.composer.ComposerError(
                    None,
                    None,
                    f"lists and mappings nested deeper than {MAX_YAML_DEPTH} levels are not valid",
                    self._mark(),
                )
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if node is not None:
            self._sizes[id(node)] = _node_size(node, self._sizes)
        return node


def _node_size(node: yaml.Node, sizes: dict[int, int]) -> int:
    if isinstance(node, yaml.ScalarNode):
        return 1 + len(node.value)
    if isinstance(node, yaml.SequenceNode):
        return 1 + sum(sizes[id(item)] for item in node.value)
    return 1 + sum(sizes[id(key)] + sizes[id(value)] for key, value in node.value)


def yaml_problem(err: yaml.YAMLError, text: str = "") -> FileReadError:
    """A FileReadError with the line and the problem of a PyYAML error in `text`."""
    if isinstance(err, yaml.MarkedYAMLError):
        mark = err.problem_mark or err.context_mark
        problem = " ".join(str(p) for p in (err.context, err.problem) if p) or str(err)
        return FileReadError(mark.line + 1 if mark is not None else 0, f"not valid YAML: {problem}")
    if isinstance(err, yaml.reader.ReaderError):  # a control character
        line = text.count("\n", 0, err.position) + 1 if text else 0
        return FileReadError(
            line, f"not valid YAML: the character #x{err.character:04x} is not valid; expected printable text"
        )
    return FileReadError(0, f"not valid YAML: {shorten(str(err).replace(chr(10), ' '), 300)}")


def compose_yaml(text: str, loader: Callable[[str], BoundedLoader] = BoundedLoader) -> yaml.Node | None:
    """The node tree of a single YAML document (None for an empty one). Raises FileReadError."""
    try:
        instance = loader(text)  # checks the characters
    except yaml.YAMLError as err:
        raise yaml_problem(err, text) from None
    try:
        node: yaml.Node | None = instance.get_single_node()
        return node
    except yaml.YAMLError as err:
        raise yaml_problem(err, text) from None
    except RecursionError:  # pragma: no cover - MAX_YAML_DEPTH is reached first
        raise FileReadError(0, f"nested too deeply (at most {MAX_YAML_DEPTH} levels)") from None
    finally:
        instance.dispose()


def load_yaml(text: str, loader: Callable[[str], BoundedLoader] = BoundedLoader) -> Any:
    """The Python data of a single YAML document (safe types only). Raises FileReadError."""
    try:
        instance = loader(text)  # checks the characters
    except yaml.YAMLError as err:
        raise yaml_problem(err, text) from None
    try:
        return instance.get_single_data()
    except yaml.YAMLError as err:
        raise yaml_problem(err, text) from None
    except RecursionError:  # pragma: no cover - MAX_YAML_DEPTH is reached first
        raise FileReadError(0, f"nested too deeply (at most {MAX_YAML_DEPTH} levels)") from None
    finally:
        instance.dispose()
