"""A run's learning curve: one column of its progress.csv (the greedy evaluation by default) as
(steps, values), read the same way by the plots (tinyrl.plot) and the sweep's table (tinyrl.sweep.report).

Reading is forgiving of what a kill leaves (a last line without its line end) and strict about damage
(a cell that is not a number): the first is skipped, the second is a TinyRLError naming its line.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from .errors import TinyRLError


def read_curve(run_dir: str | os.PathLike, metric: str = "eval_mean") -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of one progress.csv column, skipping rows where it is empty or not finite, rows
    with fewer or more fields than the header, and a last line without a line end (a run killed while
    writing it). A cell that is not a number (or a step that is not a whole number in [0, 2^63)) in a
    whole line is damage, not a kill: a TinyRLError naming its line, column and text."""
    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        raise TinyRLError(f"{run_dir} has no progress.csv: is it a run folder?")
    try:
        with open(path, newline="") as f:
            lines = f.read().splitlines(keepends=True)
        if lines and not lines[-1].endswith("\n"):
            lines.pop()                                   # cut short by a kill: any value in it may be too
        reader = csv.DictReader(lines)
        if metric not in (reader.fieldnames or []) or "step" not in (reader.fieldnames or []):
            raise TinyRLError(f"progress.csv has no column '{metric}'; columns: {reader.fieldnames}")
        pts = [p for p in (_point(r, metric, f"{path} line {reader.line_num}") for r in reader) if p is not None]
    except (UnicodeDecodeError, csv.Error) as e:
        raise TinyRLError(f"{path} is not a CSV file tinyrl can read ({e})") from None
    if not pts:
        raise TinyRLError(f"{path} has no '{metric}' values yet")
    steps, values = zip(*pts)
    return np.array(steps), np.array(values)


def env_steps_per_step(run_dir: str | os.PathLike) -> int:
    """How many environment steps one of the run's logged steps is: its spec's ``action_repeat`` (config.json's
    run.env), 1 without a repeat or without a config.json. Curves of runs with different repeats are drawn
    against env steps = step · this."""
    path = Path(run_dir) / "config.json"
    try:
        env = json.loads(path.read_text())["run"]["env"]
    except (OSError, ValueError, KeyError, TypeError):
        return 1
    repeat = env.get("action_repeat", 1) if isinstance(env, dict) else 1
    return repeat if isinstance(repeat, int) and not isinstance(repeat, bool) and repeat >= 1 else 1


def _point(row: dict, metric: str, where: str) -> tuple[int, float] | None:
    """(step, value) of a progress.csv row, or None when the row is short or long, or its value is empty
    or not finite. A value or step that is not a number is a TinyRLError naming ``where`` (path, line)."""
    if None in row.values() or None in row:            # fewer or more fields than the header
        return None
    if not row[metric].strip():                        # not logged at this step (eval_mean between evaluations)
        return None
    try:
        value = float(row[metric])
    except ValueError:
        raise TinyRLError(f"{where}: {metric} = {row[metric]!r} is not a number; fix or delete that line "
                          "(tinyrl writes numbers or empty cells)") from None
    try:
        step = int(row["step"])
    except ValueError:
        step = -1
    if not 0 <= step < 2**63:                         # an int64 step axis, as the trainer counts
        raise TinyRLError(f"{where}: step = {row['step']!r} is not a whole number in [0, 2^63); fix or delete "
                          "that line") from None
    return (step, value) if np.isfinite(value) else None
