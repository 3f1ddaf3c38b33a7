"""Strict CSV reading and atomic file writing shared by the loaders and writers.

Readers: :func:`read_csv_strict` turns a CSV file into a :class:`pandas.DataFrame` or raises
:class:`~pyomo_irr.errors.InputError` naming the file, the 1-based data row (header excluded) and
the column of the first problem, with the offending value. Nothing is returned half-loaded.
:func:`require_range` is the shared per-column range check the loaders build on.

Writers: :func:`atomic_write_text`, :func:`atomic_write_csv` and :func:`atomic_write_json` write
to a temporary file in the destination directory, ``fsync`` it and move it into place with
:func:`os.replace`, so a reader never sees a partly written file; an :class:`OSError` of the
writer names the destination. :func:`write_data_bundle` and :func:`read_data_bundle` store JSON
data and numpy arrays together in one ``.npz`` file that is read without unpickling anything.
"""

from __future__ import annotations

import csv
import difflib
import glob
import io
import json
import math
import os
import re
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pyomo_irr.errors import InputError

__all__ = [
    "atomic_write_bytes",
    "atomic_write_csv",
    "atomic_write_json",
    "atomic_write_text",
    "read_csv_strict",
    "read_data_bundle",
    "require_file",
    "require_range",
    "suggest",
    "write_data_bundle",
]

#: Pattern pandas uses in tokenizer errors, e.g. "Expected 5 fields in line 4, saw 6".
_PANDAS_LINE = re.compile(r"line (\d+)")


def suggest(name: str, valid: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest valid name, or ``""`` if none is close.

    Parameters
    ----------
    name : str
        The unknown name.
    valid : iterable of str
        The accepted names.
    """
    close = difflib.get_close_matches(name, list(valid), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def require_file(path: Path, *, source: str | os.PathLike[str] | None = None,
                 column: str | None = None) -> None:
    """Raise InputError unless ``path`` is an existing regular file.

    The message tells a directory (or other non-file) from a missing path. ``source`` and
    ``column`` say where the path came from (default: the path itself).
    """
    if path.is_file():
        return
    if path.is_dir():
        reason = "is a directory, not a file"
    elif path.exists():
        reason = "is not a regular file"
    else:
        reason = "file not found"
    if source is None:
        raise InputError(reason, source=path, column=column)
    raise InputError(f"{path}: {reason}", source=source, column=column)


def _decode(path: Path) -> str:
    """Read ``path`` as UTF-8 text, raising InputError for a missing, empty or binary file."""
    require_file(path)
    raw = path.read_bytes()
    if not raw.strip():
        raise InputError("file is empty", source=path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            f"not a UTF-8 text CSV file: undecodable byte at line {line}", source=path
        ) from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise InputError(f"not a text CSV file: NUL byte at line {line}", source=path)
    return text


def _header(text: str, path: Path) -> list[str]:
    """The stripped column names of the first line; rejects empty and duplicated names."""
    names = [name.strip() for name in next(csv.reader(io.StringIO(text)), [])]
    if not any(names):
        raise InputError("the first line, the header, is empty; it must name the columns",
                         source=path)
    for position, name in enumerate(names, start=1):
        if not name:
            raise InputError(f"header field {position} is empty", source=path)
        if names.index(name) != position - 1:
            raise InputError("column appears twice in the header", source=path, column=name)
    return names


def read_csv_strict(
    path: str | os.PathLike[str],
    required_columns: Sequence[str],
    numeric_columns: Sequence[str],
    *,
    optional_columns: Sequence[str] = (),
    blank_allowed: Sequence[str] = (),
) -> pd.DataFrame:
    """Read a CSV file, checking its columns and that every numeric cell is a finite number.

    Parameters
    ----------
    path : str or path-like
        The CSV file (UTF-8, comma separated, one header line).
    required_columns : sequence of str
        Columns that must be present.
    numeric_columns : sequence of str
        Columns (required or optional) whose cells must all be finite numbers; those present are
        returned as ``float64``. Every other column is returned as stripped ``str``.
    optional_columns : sequence of str, default=()
        Columns that may be present. A column that is neither required nor optional is an error
        (with the nearest valid name suggested), so a misspelt optional column is never silently
        ignored.

    Returns
    -------
    pandas.DataFrame
        One row per data line, in file order, with a default ``RangeIndex``; row ``i`` of the
        frame is data row ``i + 1`` in error messages.

    Raises
    ------
    InputError
        File missing, empty, not UTF-8 text, malformed (ragged rows, with the line pandas
        reports), no data rows, missing or unknown or duplicated column, or an empty, NaN,
        infinite or non-numeric cell (naming the data row, the column and the value).
    """
    path = Path(path)
    text = _decode(path)
    names = _header(text, path)
    allowed = list(required_columns) + list(optional_columns)
    for name in names:
        if name not in allowed:
            raise InputError(
                f"unknown column{suggest(name, allowed)}; allowed: {', '.join(allowed)}",
                source=path,
                column=name,
            )
    for name in required_columns:
        if name not in names:
            raise InputError(
                f"required column is missing (columns found: {', '.join(names)})",
                source=path,
                column=name,
            )
    try:
        frame = pd.read_csv(
            io.StringIO(text),
            dtype=str,
            keep_default_na=False,
            skip_blank_lines=False,
            skipinitialspace=True,
        )
    except (pd.errors.ParserError, csv.Error) as exc:
        match = _PANDAS_LINE.search(str(exc))
        where = f" at line {match.group(1)}" if match else ""
        raise InputError(f"malformed CSV{where}: {exc}", source=path) from None
    frame.columns = names
    frame = _drop_trailing_blank_rows(frame)
    if frame.empty:
        raise InputError("no data rows below the header", source=path)
    for name in names:
        frame[name] = frame[name].str.strip()
        if name not in numeric_columns:
            _require_filled(frame[name], path)
    for name in numeric_columns:
        if name in frame:
            frame[name] = _to_float(frame[name], path, blank_allowed=name in blank_allowed)
    return frame


def _drop_trailing_blank_rows(frame: pd.DataFrame) -> pd.DataFrame:
    """Drop all-empty rows at the end of the file (trailing blank lines); keep inner ones."""
    blank = (frame.fillna("").apply(lambda col: col.str.strip()) == "").all(axis=1).to_numpy()
    keep = len(frame)
    while keep > 0 and blank[keep - 1]:
        keep -= 1
    return frame.iloc[:keep].copy()


def _require_filled(column: pd.Series, path: Path) -> None:
    """Raise for the first empty cell of a text column."""
    empty = column.isna() | (column == "")
    if empty.any():
        row = int(np.argmax(empty.to_numpy()))
        raise InputError("empty cell", source=path, row=row + 1, column=str(column.name))


def _to_float(column: pd.Series, path: Path, blank_allowed: bool = False) -> pd.Series:
    """Convert a text column to float64, raising for the first empty (unless ``blank_allowed``),
    NaN or non-numeric cell."""
    values = pd.to_numeric(column, errors="coerce").astype(float)
    bad = ~np.isfinite(values.to_numpy())
    if blank_allowed:
        bad &= (column != "").to_numpy()
    if bad.any():
        row = int(np.argmax(bad))
        text = column.iloc[row]
        if not isinstance(text, str) or text == "":
            reason = "empty cell; a number is required"
        elif not math.isnan(values.iloc[row]):
            reason = f"infinite value {text!r}; a finite number is required"
        elif text.lower() in {"nan", "na", "n/a", "null", "none"}:
            reason = f"missing value {text!r}; a number is required"
        else:
            reason = f"not a number: {text!r}"
        raise InputError(reason, source=path, row=row + 1, column=str(column.name))
    return values


def require_range(
    frame: pd.DataFrame,
    column: str,
    source: str | os.PathLike[str],
    *,
    lower: float | None = None,
    upper: float | None = None,
    lower_inclusive: bool = True,
    upper_inclusive: bool = True,
    unit: str = "",
) -> None:
    """Raise InputError for the first row whose ``column`` lies outside ``[lower, upper]``.

    Parameters
    ----------
    frame : pandas.DataFrame
        Data as returned by :func:`read_csv_strict` (row ``i`` is data row ``i + 1``).
    column : str
        Numeric column to check; nothing is checked if it is absent.
    source : str or path-like
        The file named in the error.
    lower, upper : float, optional
        Bounds; ``None`` means unbounded on that side.
    lower_inclusive, upper_inclusive : bool, default=True
        Whether the bound itself is allowed.
    unit : str, default=""
        Unit shown after the bounds in the message, e.g. ``"m/s"``.
    """
    if column not in frame:
        return
    values = frame[column].to_numpy(dtype=float)
    checks: list[tuple[Callable[[np.ndarray], np.ndarray], str]] = []
    if lower is not None:
        below = (lambda v: v < lower) if lower_inclusive else (lambda v: v <= lower)
        checks.append((below, f"must be {'>=' if lower_inclusive else '>'} {lower:g} {unit}"))
    if upper is not None:
        above = (lambda v: v > upper) if upper_inclusive else (lambda v: v >= upper)
        checks.append((above, f"must be {'<=' if upper_inclusive else '<'} {upper:g} {unit}"))
    for violates, rule in checks:
        bad = violates(values)
        if bad.any():
            row = int(np.argmax(bad))
            raise InputError(
                f"value {values[row]:g} {rule.strip()}", source=source, row=row + 1, column=column
            )


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically.

    The data go to a temporary file in the same directory, which is flushed, ``fsync``-ed, given
    the destination's mode (or the umask's default for a new file) and then renamed over ``path``
    with :func:`os.replace` (atomic on POSIX and Windows). On any error the temporary file is
    removed and ``path`` is left as it was; an :class:`OSError` names ``path``.

    Parameters
    ----------
    path : str or path-like
        Destination file; its directory must exist.
    data : bytes
        The full content.

    Returns
    -------
    pathlib.Path
        The destination path.
    """
    path = Path(path)
    try:
        handle = tempfile.NamedTemporaryFile(
            "wb", dir=path.parent, prefix=f".{path.name}.", suffix=".tmp", delete=False
        )
    except OSError as exc:
        raise _naming(exc, path) from None
    try:
        with handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(handle.name, _file_mode(path))
        os.replace(handle.name, path)
    except BaseException as exc:
        Path(handle.name).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise _naming(exc, path) from None
        raise
    return path


def remove_stale_temporaries(path: str | os.PathLike[str]) -> list[Path]:
    """Delete the temporary files :func:`atomic_write_bytes` leaves beside ``path`` when the
    process is killed mid-write (``.<name>.*.tmp``); return what was removed.

    Call it only where no other process is writing ``path``, e.g. when a run starts in its
    own output folder.
    """
    path = Path(path)
    removed = []
    for stale in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        stale.unlink(missing_ok=True)
        removed.append(stale)
    return removed


def _file_mode(path: Path) -> int:
    """Mode for a written file: the one it had, else what ``open`` would give (0o666 & ~umask);
    a temporary file alone would be 0o600."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _naming(exc: OSError, path: Path) -> OSError:
    """The same error (errno and reason) naming the destination rather than a temporary file."""
    return OSError(exc.errno, exc.strerror or str(exc), os.fspath(path))


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_csv(path: str | os.PathLike[str], frame: pd.DataFrame, **to_csv: Any) -> Path:
    """Write a DataFrame as CSV atomically (see :func:`atomic_write_text`).

    Parameters
    ----------
    path : str or path-like
        Destination file.
    frame : pandas.DataFrame
        Data; put units in the column names (``depth_mm_1``, ``time_day``).
    **to_csv
        Passed to :meth:`pandas.DataFrame.to_csv` (default ``index=False``).
    """
    to_csv.setdefault("index", False)
    return atomic_write_text(path, frame.to_csv(**to_csv))


def _json_default(value: Any) -> Any:
    """Convert numpy scalars/arrays and paths for :func:`json.dumps`."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"object of type {type(value).__name__} is not JSON serialisable")


def atomic_write_json(path: str | os.PathLike[str], obj: Any, *, indent: int = 2) -> Path:
    """Write ``obj`` as JSON atomically (see :func:`atomic_write_text`).

    numpy scalars and arrays and :class:`os.PathLike` values are converted; NaN and infinity are
    rejected (``allow_nan=False``) because they are not valid JSON.

    Parameters
    ----------
    path : str or path-like
        Destination file.
    obj : object
        JSON-serialisable data.
    indent : int, default=2
        Indentation of the output.
    """
    text = json.dumps(obj, indent=indent, default=_json_default, allow_nan=False) + "\n"
    return atomic_write_text(path, text)


#: Member of a data bundle holding its JSON part (UTF-8 bytes as a uint8 array).
_BUNDLE_META = "__meta__"


def write_data_bundle(path: str | os.PathLike[str], meta: Mapping[str, Any],
                      arrays: Mapping[str, np.ndarray]) -> Path:
    """Write JSON data and numeric arrays as one ``.npz`` file, atomically.

    Parameters
    ----------
    path : str or path-like
        Destination file (conventionally ``*.npz``).
    meta : mapping
        JSON-serialisable data (numpy scalars converted; NaN allowed, as Python's json reads it).
    arrays : mapping of str to ndarray
        Arrays of numbers, booleans or strings (object arrays are refused: they would need
        pickle to be read back).

    Returns
    -------
    pathlib.Path
        The destination path.
    """
    for name, array in arrays.items():
        if name == _BUNDLE_META or np.asarray(array).dtype.hasobject:
            raise TypeError(f"array {name!r} cannot be stored in a data bundle")
    text = json.dumps(meta, default=_json_default, allow_nan=True)
    members: dict[str, Any] = {name: np.asarray(array) for name, array in arrays.items()}
    members[_BUNDLE_META] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **members)
    return atomic_write_bytes(path, buffer.getvalue())


def read_data_bundle(path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read what :func:`write_data_bundle` wrote, without unpickling anything.

    Returns
    -------
    meta : dict
        The JSON part.
    arrays : dict of str to ndarray
        The arrays.

    Raises
    ------
    InputError
        Missing file, not an ``.npz`` file, an object (pickled) array, or no valid JSON part.
    """
    path = Path(path)
    require_file(path)
    try:
        with np.load(io.BytesIO(path.read_bytes()), allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"not a data file of pyomo_irr (.npz without pickled objects): {exc}",
                         source=path) from None
    raw = arrays.pop(_BUNDLE_META, None)
    try:
        if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
            raise ValueError("no JSON part")
        meta = json.loads(raw.tobytes().decode("utf-8"))
        if not isinstance(meta, dict):
            raise ValueError("the JSON part is not an object")
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"not a data file of pyomo_irr: {exc}", source=path) from None
    return meta, arrays
