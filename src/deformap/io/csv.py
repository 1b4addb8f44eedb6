"""Planar trajectories as CSV: a header naming the columns, then one pose per line.

Columns (any order, names case-insensitive, more columns allowed and ignored): ``x``, ``y``
(metres) and ``theta`` (radians; ``yaw`` or ``heading`` accepted), and optionally ``t`` (seconds;
``time`` or ``timestamp`` accepted), which must strictly increase. Already planar: no projection.
:func:`write_csv` writes ``t,x,y,theta`` (or ``x,y,theta`` without times).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from deformap.atomic import write_text
from deformap.errors import TrajectoryFileError
from deformap.io.poses import Trajectory, check_increasing, data_lines, format_number, parse_numbers, wrap_if_outside

ALIASES = {"t": ("t", "time", "timestamp"), "x": ("x",), "y": ("y",), "theta": ("theta", "yaw", "heading")}


def _columns(path: str, line: int, header: list[str]) -> dict[str, int]:
    names = [h.strip().lower() for h in header]
    found: dict[str, int] = {}
    for key, aliases in ALIASES.items():
        hits = [i for i, name in enumerate(names) if name in aliases]
        if len(hits) > 1:
            raise TrajectoryFileError(path, line, key, f"named by more than one column ({', '.join(header)})")
        if hits:
            found[key] = hits[0]
        elif key != "t":
            raise TrajectoryFileError(path, line, key,
                                      f"no column named {' or '.join(aliases)} in the header ({', '.join(header)})")
    return found


def read_csv(path: str | os.PathLike[str]) -> Trajectory:
    """Read a CSV trajectory (see the module docstring).

    Raises:
        TrajectoryFileError: no header, a missing column, a bad number (line and column named),
            times not increasing, or no pose line.
    """
    p = str(path)
    lines = data_lines(p)
    header_line, header_text = lines[0]
    header = [h.strip() for h in header_text.split(",")]
    if all(_is_number(h) for h in header):
        raise TrajectoryFileError(p, header_line, "<header>",
                                  "expected a header naming the columns (such as t,x,y,theta), got numbers")
    cols = _columns(p, header_line, header)
    if len(lines) == 1:
        raise TrajectoryFileError(p, 0, "<file>", "a header but no pose line")
    names = tuple(h if h else f"column {i + 1}" for i, h in enumerate(header))
    order = [k for k in ("t", "x", "y", "theta") if k in cols]
    rows = []
    for number, text in lines[1:]:
        tokens = [tok.strip() for tok in text.split(",")]
        if len(tokens) < len(names):
            raise TrajectoryFileError(p, number, names[len(tokens)],
                                      f"too few values: expected {len(names)} ({','.join(header)}), got {len(tokens)}")
        if len(tokens) > len(names):
            raise TrajectoryFileError(p, number, "<line>",
                                      f"too many values: expected {len(names)} ({','.join(header)}), got {len(tokens)}")
        picked = [cols[k] for k in order]
        rows.append(parse_numbers(p, number, [tokens[i] for i in picked], [names[i] for i in picked]))
    values = np.array(rows, dtype=np.float64)
    numbers = np.array([n for n, _ in lines[1:]], dtype=np.int64)
    times = None
    if "t" in cols:
        times = values[:, 0].copy()
        check_increasing(p, times, numbers, names[cols["t"]])
        values = values[:, 1:]
    poses = values.copy()
    poses[:, 2] = wrap_if_outside(poses[:, 2])
    return Trajectory(poses=poses, timestamps=times, lines=numbers, path=p,
                      source={"format": "csv", "projection": "planar columns x, y, theta, no projection"})


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def write_csv(path: str | os.PathLike[str], poses: ArrayLike, timestamps: ArrayLike | None = None) -> Path:
    """Write planar poses (N, 3) (and optional (N,) times in seconds) as CSV, atomically."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if timestamps is None:
        header, rows = "x,y,theta", poses
    else:
        times = np.asarray(timestamps, dtype=np.float64)
        if times.shape != (poses.shape[0],):
            raise ValueError(f"timestamps: expected ({poses.shape[0]},), got {times.shape}")
        header, rows = "t,x,y,theta", np.column_stack([times, poses])
    body = "".join(",".join(map(format_number, row)) + "\n" for row in rows.tolist())
    write_text(path, header + "\n" + body)
    return Path(path)
