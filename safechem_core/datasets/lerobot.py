"""Export robomimic-layout files (demos, rollouts) as a LeRobot dataset (format v3.0).

LeRobot's own writer (``LeRobotDataset.create``) does not install beside the SDK's pins (every
lerobot release wants torch < 2.11 or gymnasium < 1.0), so this module writes its documented
layout (lerobot docs/source/lerobot-dataset-v3.mdx; paths and columns as in
src/lerobot/datasets/utils.py, dataset_metadata.py and compute_stats.py)::

    meta/info.json                            codebase_version "v3.0", fps, features, totals,
                                              data_path / video_path templates, splits
    meta/stats.json                           per feature: min, max, mean, std, count, q01..q99
    meta/tasks.parquet                        index "task" (text) -> task_index
    meta/episodes/chunk-000/file-000.parquet  per episode: episode_index, tasks, length,
                                              data/chunk_index, data/file_index,
                                              dataset_from_index, dataset_to_index,
                                              meta/episodes/chunk_index, .../file_index,
                                              stats/<feature>/<stat>, and the SDK's columns
    data/chunk-CCC/file-FFF.parquet           one row per frame, many episodes per file

Frame features: ``observation.state`` `(29,)` float32 (the SDK's layout), ``action`` `(8,)`
float32 (7 joint targets in rad + gripper width in m), ``next.reward`` and ``next.done``, and,
where the file has them, ``observation.sim_state`` `(40,)` float64 (the ``states`` rows of
`safechem_core.demos.STATE_COLUMNS`) and ``observation.ensemble_variance`` `(A,)` float32 (a
rollout's ``sigma2``); LeRobot's ``timestamp``, ``frame_index``, ``episode_index``, ``index``
and ``task_index``. Episode columns beyond LeRobot's: ``robomimic/demo`` (the demo's name),
``robomimic/masks`` (its filter keys) and, for rollouts, ``safechem/success``,
``safechem/violation_kind`` and ``safechem/seed``.

Needs ``pyarrow`` and ``pandas`` (``pip install 'safechem-shield[lerobot]'``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_dir
from ..errors import ConfigError, DatasetError, require
from ..layout import ACTION_DIM, CONTROL_HZ, OBS_BLOCKS, OBS_DIM

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk directory (LeRobot's DEFAULT_CHUNK_SIZE)
DATA_FILE_SIZE_MB = 100  # rows per data file are bounded by this (DEFAULT_DATA_FILE_SIZE_IN_MB)
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
ROBOT_TYPE = "franka_panda"
SAFECHEM_META = "safechem.json"


@dataclass(frozen=True)
class LeRobotExport:
    """A LeRobot v3.0 dataset read back (`read_lerobot`).

    Attributes:
        root: its directory. info: ``meta/info.json``. stats: ``meta/stats.json``.
        tasks: task text per task_index. episodes: one dict per episode (its parquet row).
        frames: column -> `(N, ...)` array over every frame, in ``index`` order.
    """

    root: Path
    info: dict[str, Any]
    stats: dict[str, dict[str, list[float]]]
    tasks: list[str]
    episodes: list[dict[str, Any]]
    frames: dict[str, np.ndarray]

    def episode(self, i: int) -> dict[str, np.ndarray]:
        """Frame columns of episode `i` (rows ``dataset_from_index:dataset_to_index``)."""
        ep = self.episodes[i]
        rows = slice(int(ep["dataset_from_index"]), int(ep["dataset_to_index"]))
        return {k: v[rows] for k, v in self.frames.items()}


def _names(blocks: tuple[tuple[str, int], ...]) -> list[str]:
    return [f"{name}.{i}" for name, width in blocks for i in range(width)]


def _feature(dtype: str, width: int, names: list[str] | None, fps: int) -> dict[str, Any]:
    return {"dtype": dtype, "shape": [width], "names": names, "fps": fps}


def _episode_frames(
    ep: Any, extras: Mapping[str, Any], index0: int, episode_index: int, fps: int
) -> dict[str, np.ndarray]:
    """Frame columns of one episode (`Episode` from `read_robomimic` + the rollout extras)."""
    t = ep.length
    rewards = np.zeros(t) if ep.rewards is None else np.asarray(ep.rewards, dtype=np.float64)
    dones = np.zeros(t, bool) if ep.dones is None else np.asarray(ep.dones).astype(bool)
    cols: dict[str, np.ndarray] = {
        "observation.state": np.asarray(ep.obs, dtype=np.float32),
        "action": np.asarray(ep.actions, dtype=np.float32),
        "next.reward": rewards.astype(np.float32).reshape(t),
        "next.done": dones.reshape(t),
    }
    if ep.states is not None and ep.states.shape[1] > 0:
        cols["observation.sim_state"] = np.asarray(ep.states, dtype=np.float64)
    sigma2 = extras.get("sigma2")
    if sigma2 is not None and sigma2.ndim == 2 and sigma2.shape[1] > 0:
        cols["observation.ensemble_variance"] = np.asarray(sigma2, dtype=np.float32)
    frame = np.arange(t, dtype=np.int64)
    cols["timestamp"] = (frame / fps).astype(np.float32)
    cols["frame_index"] = frame
    cols["episode_index"] = np.full(t, episode_index, dtype=np.int64)
    cols["index"] = index0 + frame
    cols["task_index"] = np.zeros(t, dtype=np.int64)
    return cols


def _features(first: Mapping[str, np.ndarray], fps: int) -> dict[str, dict[str, Any]]:
    from ..demos import STATE_COLUMNS

    names: dict[str, list[str] | None] = {
        "observation.state": _names(OBS_BLOCKS),
        "action": [f"joint_target.{i}" for i in range(ACTION_DIM - 1)] + ["gripper_width_m"],
        "observation.sim_state": _names(STATE_COLUMNS),
    }
    out = {}
    for key, value in first.items():
        width = 1 if value.ndim == 1 else int(value.shape[1])
        dtype = "bool" if value.dtype == bool else str(value.dtype)
        out[key] = _feature(dtype, width, names.get(key) if value.ndim == 2 else None, fps)
    return out


def _stats(value: np.ndarray) -> dict[str, list[float]]:
    """LeRobot's per-feature statistics (compute_stats.get_feature_stats, axis 0)."""
    x = value.astype(np.float64).reshape(value.shape[0], -1)
    out = {
        "min": x.min(axis=0).tolist(),
        "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(),
        "std": x.std(axis=0).tolist(),
        "count": [int(x.shape[0])],
    }
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = np.quantile(x, q, axis=0).tolist()
    return out


def _read_extras(path: Path, names: list[str]) -> dict[str, dict[str, Any]]:
    """Per demo the rollout extras: ``sigma2`` and the outcome attrs, where present."""
    import h5py

    out: dict[str, dict[str, Any]] = {}
    with h5py.File(path, "r") as fh:
        for name in names:
            grp = fh["data"][name]
            extra: dict[str, Any] = {k: grp.attrs[k] for k in _OUTCOME_ATTRS if k in grp.attrs}
            if "sigma2" in grp:
                extra["sigma2"] = np.asarray(grp["sigma2"][()])
            out[name] = extra
    return out


_OUTCOME_ATTRS = ("success", "violation_kind", "seed")


def _episode_row(
    i: int, name: str, frames: Mapping[str, np.ndarray], extras: Mapping[str, Any], ctx: Any
) -> dict[str, Any]:
    n = len(frames["index"])
    row: dict[str, Any] = {
        "episode_index": i,
        "tasks": [ctx.task],
        "length": n,
        "data/chunk_index": ctx.chunk,
        "data/file_index": ctx.file,
        "dataset_from_index": int(frames["index"][0]),
        "dataset_to_index": int(frames["index"][0]) + n,
        "meta/episodes/chunk_index": 0,
        "meta/episodes/file_index": 0,
        "robomimic/demo": name,
        "robomimic/masks": sorted(k for k, v in ctx.masks.items() if name in v),
    }
    for key in _OUTCOME_ATTRS:
        if key in extras:
            value = extras[key]
            row[f"safechem/{key}"] = value.item() if hasattr(value, "item") else str(value)
    for key, value in frames.items():
        for stat, values in _stats(value).items():
            row[f"stats/{key}/{stat}"] = values
    return row


@dataclass
class _Cursor:
    """Where the next episode's rows go (chunk, file) and what is buffered for that file."""

    task: str
    masks: Mapping[str, list[str]]
    chunk: int = 0
    file: int = 0
    rows: int = 0

    def advance(self) -> None:
        """The next data file (LeRobot's update_chunk_file_indices: a new chunk directory
        after CHUNKS_SIZE files)."""
        self.rows = 0
        if self.file == CHUNKS_SIZE - 1:
            self.chunk, self.file = self.chunk + 1, 0
        else:
            self.file += 1


def export_lerobot(
    src: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    fps: int | None = None,
    task: str | None = None,
) -> Path:
    """Write the demos (or rollouts) of robomimic-layout file `src` as a LeRobot v3.0 dataset.

    Args:
        src: the ``.hdf5`` file (read with `read_robomimic`; never written).
        out_dir: the dataset directory; must not exist or be empty. Written into a temporary
            directory beside it and renamed into place when complete.
        fps: frames per second (default the SDK's control rate, `layout.CONTROL_HZ`).
        task: the task text of every episode (default ``env_args["task"]``).

    Raises:
        DatasetError: `src` is not readable. ConfigError: `out_dir` is not usable.
        DependencyNotInstalled: pyarrow or pandas is missing.
    """
    from .robomimic import read_robomimic

    pa = require("pyarrow", "lerobot")
    pq = require("pyarrow.parquet", "lerobot", package="pyarrow")
    pd = require("pandas", "lerobot")
    rate = int(fps if fps is not None else CONTROL_HZ)
    if rate <= 0:
        raise ConfigError(f"--fps {rate}: must be a positive integer. Fix: e.g. --fps 50.")
    source, target = Path(src), Path(out_dir)
    _check_target(source, target)
    ds = read_robomimic(source, with_hash=False)
    text = task or str(ds.env_args.get("task") or "unknown")
    extras = _read_extras(source, [ep.name for ep in ds.episodes])
    cursor = _Cursor(task=text, masks=ds.masks)
    row_mb = _row_bytes(ds, extras) / 2**20
    with atomic_dir(target) as tmp:
        buffered: list[dict[str, np.ndarray]] = []
        all_frames: list[dict[str, np.ndarray]] = []
        rows: list[dict[str, Any]] = []
        index0 = 0
        for i, ep in enumerate(ds.episodes):
            if buffered and (cursor.rows + ep.length) * row_mb > DATA_FILE_SIZE_MB:
                _write_frames(pa, pq, tmp, cursor, buffered)
                buffered = []
                cursor.advance()
            frames = _episode_frames(ep, extras[ep.name], index0, i, rate)
            rows.append(_episode_row(i, ep.name, frames, extras[ep.name], cursor))
            buffered.append(frames)
            all_frames.append(frames)
            cursor.rows += ep.length
            index0 += ep.length
        _write_frames(pa, pq, tmp, cursor, buffered)
        _write_meta(pa, pq, pd, tmp, rows, all_frames, text, rate, ds.env_args)
    return target


def _row_bytes(ds: Any, extras: Mapping[str, Mapping[str, Any]]) -> int:
    ep = ds.episodes[0]
    sim = 0 if ep.states is None else ep.states.shape[1] * 8
    sigma2 = extras[ep.name].get("sigma2")
    var = 0 if sigma2 is None or sigma2.ndim != 2 else sigma2.shape[1] * 4
    return (OBS_DIM + ACTION_DIM) * 4 + sim + var + 4 + 1 + 4 + 4 * 8


def _check_target(source: Path, target: Path) -> None:
    if source.resolve().is_relative_to(target.resolve()):
        raise ConfigError(
            f"OUT_DIR {target}: contains the input {source}. Fix: export to another directory."
        )
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise ConfigError(
            f"OUT_DIR {target}: exists and is not an empty directory; the export never writes "
            "over files. Fix: name a new directory (or remove that one)."
        )


def _column(pa: Any, value: np.ndarray) -> Any:
    """A 2-D array as a fixed-size list column (what LeRobot's features of shape (d,) load
    as), a 1-D one as a plain column."""
    if value.ndim == 1:
        return pa.array(value)
    flat = pa.array(np.ascontiguousarray(value).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, int(value.shape[1]))


def _write_frames(
    pa: Any, pq: Any, root: Path, cursor: _Cursor, episodes: list[dict[str, np.ndarray]]
) -> None:
    keys = list(episodes[0])
    table = pa.table(
        {k: _column(pa, np.concatenate([ep[k] for ep in episodes], axis=0)) for k in keys}
    )
    path = root / DATA_PATH.format(chunk_index=cursor.chunk, file_index=cursor.file)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _write_meta(
    pa: Any,
    pq: Any,
    pd: Any,
    root: Path,
    rows: list[dict[str, Any]],
    frames: list[dict[str, np.ndarray]],
    task: str,
    fps: int,
    env_args: Mapping[str, Any],
) -> None:
    meta = root / "meta"
    meta.mkdir()
    episodes = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    episodes.parent.mkdir(parents=True)
    table = pa.Table.from_pylist(rows)
    if table.schema.field("robomimic/masks").type == pa.list_(pa.null()):  # no filter keys
        index = table.schema.get_field_index("robomimic/masks")
        masks = pa.array([[] for _ in rows], type=pa.list_(pa.string()))
        table = table.set_column(index, "robomimic/masks", masks)
    pq.write_table(table, episodes)
    tasks = pd.DataFrame({"task_index": [0]}, index=pd.Index([task], name="task"))
    tasks.to_parquet(meta / "tasks.parquet")
    everything = {k: np.concatenate([f[k] for f in frames], axis=0) for k in frames[0]}
    stats = {k: _stats(v) for k, v in everything.items()}
    (meta / "stats.json").write_text(json.dumps(stats, indent=2))
    n_frames = int(everything["index"].shape[0])
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(rows),
        "total_frames": n_frames,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_SIZE_MB,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{len(rows)}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": _features(frames[0], fps),
    }
    (meta / "info.json").write_text(json.dumps(info, indent=2))
    # the source's env_args (simulator, task, config, replay) beside LeRobot's own files
    (meta / SAFECHEM_META).write_text(json.dumps({"env_args": dict(env_args)}, indent=2))


def read_lerobot(root: str | os.PathLike[str]) -> LeRobotExport:
    """Read a LeRobot v3.0 dataset directory (no video features) back into arrays.

    Raises:
        DatasetError: the directory, the missing file or the unsupported version, and the fix.
    """
    pq = require("pyarrow.parquet", "lerobot", package="pyarrow")
    base = Path(root)
    info_path = base / "meta" / "info.json"
    if not info_path.is_file():
        raise DatasetError(f"{base}: no meta/info.json; not a LeRobot dataset directory.")
    info = json.loads(info_path.read_text())
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise DatasetError(
            f"{base}: codebase_version {info.get('codebase_version')!r}; this reader reads "
            f"{CODEBASE_VERSION}. Fix: convert it with LeRobot's convert_dataset_v21_to_v30."
        )
    episodes: list[dict[str, Any]] = []
    for path in sorted((base / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        episodes.extend(pq.read_table(path).to_pylist())
    tables = [pq.read_table(p) for p in sorted((base / "data").glob("chunk-*/file-*.parquet"))]
    frames: dict[str, np.ndarray] = {}
    for key in tables[0].column_names:
        frames[key] = np.concatenate([_to_numpy(t.column(key)) for t in tables], axis=0)
    order = np.argsort(frames["index"], kind="stable")
    frames = {k: v[order] for k, v in frames.items()}
    tasks_table = pq.read_table(base / "meta" / "tasks.parquet").to_pylist()
    tasks = [str(r["task"]) for r in sorted(tasks_table, key=lambda r: r["task_index"])]
    stats = json.loads((base / "meta" / "stats.json").read_text())
    return LeRobotExport(base, info, stats, tasks, episodes, frames)


def _to_numpy(column: Any) -> np.ndarray:
    chunks = []
    for chunk in column.chunks:
        width = getattr(chunk.type, "list_size", None)  # a fixed-size list: a (d,) feature
        if width is not None:
            flat = chunk.flatten().to_numpy(zero_copy_only=False)
            chunks.append(flat.reshape(len(chunk), width))
        else:
            chunks.append(chunk.to_numpy(zero_copy_only=False))
    return np.concatenate(chunks, axis=0)
