"""Read a stress series from CSV: header exactly `t,sigma,tau` (s, Pa, Pa), one sample per line.

Every problem is a one-line UserError naming the file and the line: missing or unknown columns,
non-numeric cells, NaN or inf, time not strictly increasing, no data, fewer than MIN_ROWS samples.
The file is read through user_file.read_user_text, so a device, a FIFO or a runaway file is refused.
"""

import csv
import io
from pathlib import Path

import numpy as np

from flexrobot_common.errors import UserError
from flexrobot_common.user_file import MAX_TABLE_BYTES, read_user_text

from .replay import StressSeries

COLUMNS = ("t", "sigma", "tau")
MIN_ROWS = 3        # a start, a reversal and an end: fewer samples hold no stress cycle


def _scan_for_error(path: Path, lines: list[str], order: list[int]) -> None:
    """Find the first bad line the fast parser tripped over and raise a UserError naming it."""
    prev_t = None
    for lineno, row in enumerate(csv.reader(io.StringIO("".join(lines[1:]))), start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(COLUMNS):
            raise UserError(f"{path}: line {lineno} has {len(row)} cells, expected {len(COLUMNS)} (t,sigma,tau)")
        values = []
        for col, cell in zip(COLUMNS, (row[i] for i in order), strict=True):
            try:
                v = float(cell)
            except ValueError:
                raise UserError(f"{path}: line {lineno}: {col} is not a number: {cell.strip()!r}") from None
            if not np.isfinite(v):
                raise UserError(f"{path}: line {lineno}: {col} is {cell.strip()} (must be finite)")
            values.append(v)
        if prev_t is not None and not values[0] > prev_t:
            raise UserError(f"{path}: line {lineno}: time {values[0]!r} s does not increase (previous {prev_t!r} s)")
        prev_t = values[0]


def read_stress_csv(path, point_name: str | None = None) -> StressSeries:
    """One point's (t, sigma, tau) from a CSV file; the point is named after the file stem."""
    p = Path(path)
    text = read_user_text(p, "CSV", max_bytes=MAX_TABLE_BYTES, encoding="utf-8-sig")
    lines = text.splitlines(keepends=True)
    if not lines or not text.strip():
        raise UserError(f"{p} is empty (expected the header t,sigma,tau and data lines)")
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    for col in COLUMNS:
        if col not in header:
            raise UserError(f"{p}: header lacks column {col!r} (expected exactly t,sigma,tau, got {','.join(header)})")
    extra = [h for h in header if h not in COLUMNS]
    if extra or len(header) != len(COLUMNS):
        raise UserError(f"{p}: header must be exactly t,sigma,tau, got {','.join(header)}")
    order = [header.index(c) for c in COLUMNS]
    body = "".join(lines[1:])
    if not body.strip():
        raise UserError(f"{p} has a header but no data lines")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        _scan_for_error(p, lines, order)
        raise UserError(f"{p}: cannot parse the data lines as numbers") from None
    if data.shape[1] != len(COLUMNS):
        _scan_for_error(p, lines, order)
        raise UserError(f"{p}: data lines must have {len(COLUMNS)} cells (t,sigma,tau)")
    data = data[:, order]
    if not np.all(np.isfinite(data)) or np.any(np.diff(data[:, 0]) <= 0):
        _scan_for_error(p, lines, order)
        raise UserError(f"{p}: values must be finite and time strictly increasing")
    if data.shape[0] < MIN_ROWS:
        raise UserError(f"{p} has {data.shape[0]} data line(s): a stress history needs at least {MIN_ROWS} "
                        f"samples (a start, a reversal and an end) to hold a cycle")
    name = point_name if point_name is not None else p.stem
    return StressSeries(point_names=[name], t_s=np.ascontiguousarray(data[:, 0]),
                        sigma_pa=np.ascontiguousarray(data[:, 1:2]), tau_pa=np.ascontiguousarray(data[:, 2:3]),
                        messages_read=0, truncated=False, source=str(p))
