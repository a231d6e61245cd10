"""Reading the numeric CSV files of tracks and lines, with one clear error per kind of bad file."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_number_table(path, delimiter: str, columns: str, kind: str) -> np.ndarray:
    """Rows (M, C) of a CSV of finite numbers with the C columns named in `columns` ("x_m, y_m, ..."); `#` starts a comment."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: {kind} file not found")
    try:
        rows = np.loadtxt(path, delimiter=delimiter, comments="#", ndmin=2)
    except ValueError as error:
        raise ValueError(f"{path}: not a {kind} CSV of numbers separated by {delimiter!r} ({error})") from None
    expected = len(columns.split(delimiter))
    if rows.shape[1] != expected:
        raise ValueError(f"{path}: expected {expected} columns ({columns}), got {rows.shape[1]}")
    if not np.all(np.isfinite(rows)):
        raise ValueError(f"{path}: {kind} holds NaN or infinite values")
    return rows
