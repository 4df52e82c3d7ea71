"""Training's per-member CSV logs: read them, and turn them into TensorBoard scalars.

`safechem_core.ensemble.train` writes ``<checkpoint>.logs/member_XX.csv`` (one row per epoch:
``epoch``, ``steps`` (gradient steps so far), ``train_nll``, ``valid_nll`` (empty where not
evaluated), ``elapsed_s``). The report draws them (`figures.training_curves_figure`) and
`write_tensorboard` writes them as TensorBoard event files, one run per member, every numeric
column but the step counters as a scalar against gradient steps::

    tensorboard --logdir RUN/tensorboard

Needs the ``tensorboard`` package for the event files (``pip install
'safechem-shield[tensorboard]'``); reading the logs does not.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

from ..atomic import atomic_dir
from ..errors import require

#: columns that count steps or time rather than measure training
_AXES = ("epoch", "steps", "elapsed_s")


@dataclass(frozen=True)
class MemberLog:
    """One member's CSV log.

    Attributes:
        name: the file's stem (``member_00``).
        steps: gradient steps at each row (the epoch number where a log has no ``steps``).
        elapsed_s: seconds since the member's training started, per row (0 where absent).
        scalars: column -> value per row (NaN where the row left it empty).
    """

    name: str
    steps: list[int]
    elapsed_s: list[float]
    scalars: dict[str, list[float]]


def _number(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _step(row: dict[str, str]) -> int:
    value = _number(row.get("steps") or row.get("epoch"))
    return int(value) if math.isfinite(value) else 0


def read_member_logs(logs_dir: str | os.PathLike[str]) -> list[MemberLog]:
    """Every ``member_*.csv`` of `logs_dir`, in member order ([] when there are none)."""
    out = []
    for path in sorted(Path(logs_dir).glob("member_*.csv")):
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.DictReader(fh))
        columns = [c for c in (rows[0] if rows else {}) if c not in _AXES]
        out.append(
            MemberLog(
                name=path.stem,
                steps=[_step(r) for r in rows],
                elapsed_s=[_number(r.get("elapsed_s") or "0") for r in rows],
                scalars={c: [_number(r.get(c)) for r in rows] for c in columns},
            )
        )
    return out


def write_tensorboard(logs_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str]) -> Path:
    """Write `logs_dir`'s member logs as TensorBoard event files under `out_dir`/member_XX/.

    `out_dir` is replaced as a whole (written beside it, then renamed), so a reader never sees
    half a run. Wall times are the logs' ``elapsed_s`` (seconds from the member's start).

    Raises:
        DependencyNotInstalled: the tensorboard package is missing.
    """
    writer_mod = require(
        "tensorboard.summary.writer.event_file_writer", "tensorboard", package="tensorboard"
    )
    protos = require("tensorboard.compat.proto.event_pb2", "tensorboard", package="tensorboard")
    summary_pb2 = require(
        "tensorboard.compat.proto.summary_pb2", "tensorboard", package="tensorboard"
    )
    target = Path(out_dir)
    with atomic_dir(target) as tmp:
        for log in read_member_logs(logs_dir):
            writer = writer_mod.EventFileWriter(str(tmp / log.name))
            for i, step in enumerate(log.steps):
                values = [
                    summary_pb2.Summary.Value(tag=tag, simple_value=vals[i])
                    for tag, vals in log.scalars.items()
                    if math.isfinite(vals[i])
                ]
                if values:
                    event = protos.Event(
                        wall_time=log.elapsed_s[i],
                        step=step,
                        summary=summary_pb2.Summary(value=values),
                    )
                    writer.add_event(event)
            writer.close()
    return target
