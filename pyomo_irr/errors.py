"""Exceptions raised by pyomo_irr.

Every error that stems from the user's data or configuration is an :class:`InputError` whose
message names where the problem is (file, row, column or parameter) and the offending value.
Solver failures that the caller asked to be raised are :class:`SolverError`.
"""

from __future__ import annotations

from os import PathLike


class InputError(ValueError):
    """Bad input data or configuration.

    Parameters
    ----------
    message : str
        What is wrong, including the offending value.
    source : str or path-like, optional
        The file (or config section) the value came from.
    row : int, optional
        1-based data row in ``source`` (header excluded), if the problem is in one row.
    column : str, optional
        The column, key or parameter name.
    """

    def __init__(
        self,
        message: str,
        *,
        source: str | PathLike[str] | None = None,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        self.source = None if source is None else str(source)
        self.row = row
        self.column = column
        where = []
        if self.source is not None:
            where.append(self.source)
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column/parameter '{column}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class SolverError(RuntimeError):
    """A solver failed and the caller asked for failures to be raised, or its derivatives could
    not be built (out of memory)."""
