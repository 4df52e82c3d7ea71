"""Reading and writing demonstrations in robomimic's HDF5 layout (spec/SPEC.md, "Files on disk").

The layout (after robomimic's dataset documentation)::

    data/                      attrs: total (int, samples in all demos), env_args (JSON string:
                                 robomimic's env_name / type / env_kwargs and the SDK's keys,
                                 `safechem_core.datasets.env_meta`)
      demo_<i>/                attrs: num_samples (int, T)
        actions   (T, 8)       7 joint-position targets (rad) + gripper width (m)
        rewards   (T,)
        dones     (T,)
        states    (T, S)       simulator state (S may be 0 when none was recorded)
        obs/<key>       (T, w) keys of the 29-D layout: tcp_pose 7, gripper 2, joint_pos 7,
        next_obs/<key>  (T, w)   joint_vel 7, object_pos 3, goal_pos 3
    mask/train, mask/valid     byte strings of demo names (filter keys)

Other datasets' keys are mapped onto the layout with an `obs_keys` mapping
(`safechem_core.datasets.obs_keys`).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..errors import DatasetError
from ..layout import ACTION_DIM, OBS_BLOCKS, OBS_DIM, OBS_SLICES
from .env_meta import robomimic_env_meta
from .obs_keys import SourceColumns, block_width, resolve_obs_keys

_DEMO_RE = re.compile(r"^demo_(\d+)$")

#: demonstrations held in memory by a collection or a training run (5x the paper's 4,000 per
#: task); more is refused before the work starts, with this bound in the message
MAX_DEMOS = 20_000


@dataclass(frozen=True)
class Episode:
    """One demonstration in the SDK's layout.

    Attributes:
        name: the demo's group name, e.g. ``"demo_3"``.
        obs: `(T, 29)` observations (layout of `safechem_core.layout`).
        actions: `(T, 8)` joint targets (rad) + gripper width (m).
        rewards: `(T,)`; dones: `(T,)` (1 at the last step of a finished demo).
        next_obs: `(T, 29)` or None (writers then use obs shifted by one step).
        states: `(T, S)` simulator states or None.
    """

    name: str
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray | None = None
    dones: np.ndarray | None = None
    next_obs: np.ndarray | None = None
    states: np.ndarray | None = None

    @property
    def length(self) -> int:
        return int(self.obs.shape[0])


@dataclass(frozen=True)
class RobomimicDataset:
    """A dataset file read into memory.

    Attributes:
        path: the file.
        episodes: every demo in the file (or the requested ones), in demo-index order.
        env_args: the parsed ``data.attrs["env_args"]``.
        masks: filter key -> demo names (``mask/train``, ``mask/valid``, ...).
        sha256: hex digest of the file's bytes (the dataset's identity in checkpoints).
    """

    path: Path
    episodes: list[Episode]
    env_args: dict[str, Any]
    masks: dict[str, list[str]] = field(default_factory=dict)
    sha256: str = ""

    def split(self, filter_key: str | None) -> list[Episode]:
        """The episodes named by a filter key (all episodes for None)."""
        if filter_key is None:
            return list(self.episodes)
        if filter_key not in self.masks:
            raise DatasetError(
                f"{self.path}: no filter key mask/{filter_key}; the file has "
                f"{sorted(self.masks)}. Fix: choose one of those or None (all demos)."
            )
        wanted = set(self.masks[filter_key])
        return [ep for ep in self.episodes if ep.name in wanted]

    @property
    def n_samples(self) -> int:
        return sum(ep.length for ep in self.episodes)

    @property
    def env_meta(self) -> dict[str, Any]:
        """`env_args` as robomimic reads them (valid ``env_name`` / ``type`` / ``env_kwargs``
        also for files written before the SDK stored them)."""
        return robomimic_env_meta(self.env_args)


def file_sha256(path: str | os.PathLike[str], chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def _demo_names(data: Any) -> list[str]:
    names = [k for k in data.keys() if _DEMO_RE.match(k)]
    return sorted(names, key=lambda k: int(_DEMO_RE.match(k).group(1)))  # type: ignore[union-attr]


def _open(path: Path) -> Any:
    import h5py

    if not path.exists():
        raise DatasetError(f"{path}: file not found. Fix: check the --dataset path.")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(
            f"{path}: not a readable HDF5 file ({exc}). Fix: pass a robomimic-layout .hdf5 file."
        ) from None


def _read_masks(path: Path, fh: Any) -> dict[str, list[str]]:
    masks: dict[str, list[str]] = {}
    if "mask" in fh:
        for key in fh["mask"].keys():
            raw = fh["mask"][key][()]
            masks[key] = [v.decode() if isinstance(v, bytes) else str(v) for v in np.ravel(raw)]
    return masks


def _read_obs(
    path: Path,
    demo: str,
    group: Any,
    sources: Mapping[str, tuple[SourceColumns, ...]],
    length: int,
) -> np.ndarray:
    """`(T, 29)` observations of one demo's ``obs`` (or ``next_obs``) group."""
    available = sorted(group.keys())
    blocks = []
    for block, _ in OBS_BLOCKS:
        parts = []
        for src in sources[block]:
            if src.key not in group:
                raise DatasetError(
                    f"{path}: demo {demo!r} has no observation key {group.name}/{src.key} "
                    f"(needed for block {block!r}); available keys: {available}. Fix: map it "
                    "with the obs_keys setting, e.g. --obs-keys "
                    f'\'{{"{block}": ["<key>"]}}\'.'
                )
            arr = np.asarray(group[src.key][()], dtype=np.float64)
            if arr.ndim == 1:
                arr = arr[:, None]
            if arr.shape[0] != length:
                raise DatasetError(
                    f"{path}: {group.name}/{src.key} has {arr.shape[0]} rows but demo {demo!r} "
                    f"has {length} actions. Fix: rewrite the demo with one row per step."
                )
            try:
                parts.append(src.take(arr))
            except IndexError:
                raise DatasetError(
                    f"{path}: column selection {src.columns} of {group.name}/{src.key} is out "
                    f"of range (the key has {arr.reshape(length, -1).shape[1]} columns). Fix: "
                    "correct the obs_keys mapping."
                ) from None
        value = np.concatenate(parts, axis=1)
        if value.shape[1] != block_width(block):
            raise DatasetError(
                f"{path}: block {block!r} of demo {demo!r} gets {value.shape[1]} columns from "
                f"{[s.key for s in sources[block]]} but needs {block_width(block)}. Fix: "
                "correct the obs_keys mapping (select columns with 'key[i,j,...]')."
            )
        blocks.append(value)
    return np.concatenate(blocks, axis=1)


def read_robomimic(
    path: str | os.PathLike[str],
    obs_keys: Mapping[str, str | Sequence[str]] | None = None,
    *,
    demos: Sequence[str] | None = None,
    next_obs: bool = False,
    with_hash: bool = True,
) -> RobomimicDataset:
    """Read a robomimic-layout file into the SDK's layout, checking its schema.

    Args:
        path: the ``.hdf5`` file.
        obs_keys: block -> source keys mapping (see `safechem_core.datasets.obs_keys`).
        demos: read only these demos (default: all, in index order).
        next_obs: also read ``next_obs`` (off by default: training does not need it).
        with_hash: compute the file's sha256 (the dataset identity stored in checkpoints).

    Raises:
        DatasetError: naming the file, the demo and the key, with the keys that exist.
    """
    p = Path(path)
    sources = resolve_obs_keys(obs_keys)
    with _open(p) as fh:
        if "data" not in fh:
            raise DatasetError(
                f"{p}: no root group 'data' (top-level keys: {sorted(fh.keys())}). Fix: pass a "
                "robomimic-layout file (data/demo_<i>/...)."
            )
        data = fh["data"]
        raw_env_args = data.attrs.get("env_args", "{}")
        if isinstance(raw_env_args, bytes):
            raw_env_args = raw_env_args.decode()
        try:
            env_args = json.loads(raw_env_args)
        except (TypeError, json.JSONDecodeError):
            raise DatasetError(
                f"{p}: data.attrs['env_args'] is not a JSON string ({raw_env_args!r:.80}). Fix: "
                "store json.dumps({...}) there."
            ) from None
        names = _demo_names(data)
        if demos is not None:
            missing = sorted(set(demos) - set(names))
            if missing:
                raise DatasetError(f"{p}: demos {missing[:5]} are not in the file.")
            names = [n for n in names if n in set(demos)]
        if not names:
            raise DatasetError(f"{p}: data/ holds no demo_<i> groups. Fix: write demos first.")
        if len(names) > MAX_DEMOS:
            raise DatasetError(
                f"{p}: {len(names)} demos exceed the bound {MAX_DEMOS} read into memory at "
                f"once. Fix: read a subset (demos=[...]) or split the file."
            )
        episodes = [_read_demo(p, data[name], name, sources, next_obs) for name in names]
        masks = _read_masks(p, fh)
    return RobomimicDataset(
        path=p,
        episodes=episodes,
        env_args=env_args if isinstance(env_args, dict) else {"value": env_args},
        masks=masks,
        sha256=file_sha256(p) if with_hash else "",
    )


def _read_demo(
    path: Path,
    group: Any,
    name: str,
    sources: Mapping[str, tuple[SourceColumns, ...]],
    next_obs: bool,
) -> Episode:
    for key in ("actions", "obs"):
        if key not in group:
            raise DatasetError(
                f"{path}: demo {name!r} has no {key!r}; it has {sorted(group.keys())}. Fix: "
                "write every demo with actions and obs/<key> datasets."
            )
    actions = np.asarray(group["actions"][()], dtype=np.float64)
    if actions.ndim != 2 or actions.shape[1] != ACTION_DIM:
        raise DatasetError(
            f"{path}: demo {name!r} actions have shape {actions.shape}, expected (T, "
            f"{ACTION_DIM}) (7 joint targets + gripper width). Fix: convert the actions."
        )
    length = actions.shape[0]
    declared = group.attrs.get("num_samples")
    if declared is not None and int(declared) != length:
        raise DatasetError(
            f"{path}: demo {name!r} declares num_samples={int(declared)} but has {length} "
            "actions. Fix: rewrite the demo (the file may be truncated)."
        )
    obs = _read_obs(path, name, group["obs"], sources, length)
    _check_finite(path, name, "actions", actions)
    _check_finite(path, name, "obs", obs)
    nxt = None
    if next_obs and "next_obs" in group:
        nxt = _read_obs(path, name, group["next_obs"], sources, length)

    def _opt(key: str) -> np.ndarray | None:
        return np.asarray(group[key][()]) if key in group else None

    return Episode(
        name=name,
        obs=obs,
        actions=actions,
        rewards=_opt("rewards"),
        dones=_opt("dones"),
        next_obs=nxt,
        states=_opt("states"),
    )


def _check_finite(path: Path, name: str, key: str, value: np.ndarray) -> None:
    """Refuse NaN / inf before anything trains on them (why: the loss goes NaN silently and
    the checkpoint's weights with it)."""
    bad = ~np.isfinite(value)
    if bad.any():
        step, col = (int(i) for i in np.argwhere(bad)[0])
        raise DatasetError(
            f"{path}: demo {name!r} {key}[{step}, {col}] = {value[step, col]} ({int(bad.sum())} "
            f"non-finite values in {key}); training needs finite {key}. Fix: drop or repair "
            "that demo (e.g. recollect it) before training."
        )


def check_finite(dataset: RobomimicDataset) -> None:
    """Raise `DatasetError` unless every obs and action of `dataset` is finite (for datasets
    built in memory; `read_robomimic` checks files as it reads them)."""
    for ep in dataset.episodes:
        _check_finite(dataset.path, ep.name, "actions", np.asarray(ep.actions))
        _check_finite(dataset.path, ep.name, "obs", np.asarray(ep.obs))


def check_robomimic(
    path: str | os.PathLike[str],
    obs_keys: Mapping[str, str | Sequence[str]] | None = None,
) -> RobomimicDataset:
    """Validate a file's schema (root group, attrs, per-demo datasets, masks); return it read.

    Beyond what `read_robomimic` enforces, checks ``data.attrs['total']`` against the demos, that
    ``rewards``/``dones``/``states`` exist with one row per step, that every value is finite and
    that the masks name demos of the file.
    """
    ds = read_robomimic(path, obs_keys, next_obs=True)
    p = ds.path
    with _open(p) as fh:
        total = fh["data"].attrs.get("total")
    if total is None or int(total) != ds.n_samples:
        raise DatasetError(
            f"{p}: data.attrs['total'] is {None if total is None else int(total)} but the demos "
            f"hold {ds.n_samples} samples. "
            "Fix: set total to the sum of num_samples."
        )
    for ep in ds.episodes:
        for key in ("rewards", "dones", "states"):
            value = getattr(ep, key)
            if value is None or value.shape[0] != ep.length:
                got = None if value is None else value.shape
                raise DatasetError(
                    f"{p}: demo {ep.name!r} {key} has shape {got}, expected {ep.length} rows. "
                    f"Fix: write data/{ep.name}/{key}."
                )
        for key, value in (("obs", ep.obs), ("actions", ep.actions)):
            if not np.all(np.isfinite(value)):
                raise DatasetError(f"{p}: demo {ep.name!r} {key} contain NaN or inf.")
    names = {ep.name for ep in ds.episodes}
    for key, listed in ds.masks.items():
        unknown = sorted(set(listed) - names)
        if unknown:
            raise DatasetError(
                f"{p}: mask/{key} names demos not in the file: {unknown[:5]}. Fix: rewrite the "
                "mask."
            )
    return ds


def _as_episode(index: int, item: Episode | Mapping[str, Any]) -> Episode:
    if isinstance(item, Episode):
        return item
    data = dict(item)
    data.setdefault("name", f"demo_{index}")
    return Episode(**data)


def write_robomimic(
    path: str | os.PathLike[str],
    episodes: Sequence[Episode | Mapping[str, Any]],
    env_args: Mapping[str, Any],
    *,
    masks: Mapping[str, Sequence[str]] | None = None,
    compression: str | None = None,
) -> Path:
    """Write demonstrations in robomimic's layout, atomically (temp file + rename).

    Args:
        path: the ``.hdf5`` file to (over)write.
        episodes: `Episode` records or mappings with the same fields (``obs`` `(T, 29)`,
            ``actions`` `(T, 8)`, optional ``rewards``, ``dones``, ``next_obs``, ``states``,
            ``name``). Missing rewards/dones default to zeros with a 1 at the last step of
            dones; missing next_obs is obs shifted by one step (last row repeated); missing
            states are stored as a `(T, 0)` array.
        env_args: JSON-serialisable: simulator, task, config; stored with robomimic's
            ``env_name`` / ``type`` / ``env_kwargs`` made valid (`robomimic_env_meta`).
        masks: filter key -> demo names (e.g. ``{"train": [...], "valid": [...]}``).
        compression: h5py compression for the arrays (e.g. ``"gzip"``), default none.

    Returns:
        The path written.
    """
    import h5py

    eps = [_as_episode(i, item) for i, item in enumerate(episodes)]
    if not eps:
        raise DatasetError(f"{path}: no episodes to write. Fix: pass at least one episode.")
    try:
        env_json = json.dumps(robomimic_env_meta(env_args))
    except TypeError as exc:
        raise DatasetError(f"{path}: env_args is not JSON-serialisable ({exc}).") from None
    except DatasetError as exc:
        raise DatasetError(f"{path}: {exc}") from None
    seen: set[str] = set()
    for ep in eps:
        _check_episode(Path(path), ep)
        if ep.name in seen:
            raise DatasetError(f"{path}: two episodes are named {ep.name!r}; names must differ.")
        seen.add(ep.name)
    for key, listed in (masks or {}).items():
        unknown = sorted(set(listed) - seen)
        if unknown:
            raise DatasetError(f"{path}: mask {key!r} names unknown demos {unknown[:5]}.")
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as fh:
        data = fh.create_group("data")
        data.attrs["total"] = int(sum(ep.length for ep in eps))
        data.attrs["env_args"] = env_json
        for ep in eps:
            _write_demo(data, ep, compression)
        if masks:
            grp = fh.create_group("mask")
            for key, listed in masks.items():
                grp.create_dataset(key, data=np.array([s.encode() for s in listed], dtype="S"))
    return Path(path)


def _check_episode(path: Path, ep: Episode) -> None:
    t = ep.length
    if ep.obs.ndim != 2 or ep.obs.shape[1] != OBS_DIM:
        raise DatasetError(f"{path}: episode {ep.name!r} obs shape {ep.obs.shape}, need (T, 29).")
    if ep.actions.shape != (t, ACTION_DIM):
        raise DatasetError(
            f"{path}: episode {ep.name!r} actions shape {ep.actions.shape}, need ({t}, "
            f"{ACTION_DIM})."
        )
    if not _DEMO_RE.match(ep.name):
        raise DatasetError(f"{path}: episode name {ep.name!r} is not demo_<i>.")


def _write_demo(data: Any, ep: Episode, compression: str | None) -> None:
    t = ep.length
    grp = data.create_group(ep.name)
    grp.attrs["num_samples"] = t
    rewards = np.zeros(t) if ep.rewards is None else np.asarray(ep.rewards, dtype=np.float64)
    if ep.dones is None:
        dones = np.zeros(t, dtype=np.int64)
        dones[-1] = 1
    else:
        dones = np.asarray(ep.dones)
    states = np.zeros((t, 0)) if ep.states is None else np.asarray(ep.states, dtype=np.float64)
    nxt = ep.next_obs
    if nxt is None:
        nxt = np.concatenate([ep.obs[1:], ep.obs[-1:]], axis=0)
    kw: dict[str, Any] = {"compression": compression} if compression else {}
    grp.create_dataset("actions", data=np.asarray(ep.actions, dtype=np.float64), **kw)
    grp.create_dataset("rewards", data=rewards)
    grp.create_dataset("dones", data=dones)
    grp.create_dataset("states", data=states, **kw)
    for group_name, values in (("obs", ep.obs), ("next_obs", nxt)):
        sub = grp.create_group(group_name)
        for block, _ in OBS_BLOCKS:
            sub.create_dataset(
                block, data=np.asarray(values[:, OBS_SLICES[block]], dtype=np.float64), **kw
            )
