"""The one reader and writer of rollout files' calibration content (spec/CALIBRATION.md §3).

Reads saved per-step variances + outcomes (.npz or HDF5) for calibration; the pipeline's
rollouts (`safechem_core.pipeline.rollouts`) are written and read through the same HDF5
functions here, so the estimator identity lives in one place: the file's root attributes
``estimator_key`` (the string key) and ``estimator_identity`` (the `EstimatorIdentity` as
JSON). Files written before the key was renamed call it ``checkpoint_hash`` (the reader takes
either; .npz files likewise), and files older still kept it on the ``data`` group; the reader
falls back to that.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DatasetError
from ..interfaces import CheckpointHashAlias
from ..schemas import EstimatorIdentity

#: root attributes (and npz keys) that bind the file to the estimator that made it
KEY_ATTR = "estimator_key"
IDENTITY_ATTR = "estimator_identity"
#: `KEY_ATTR`'s name in files written before the rename: still read, never written
OLD_KEY_ATTR = "checkpoint_hash"

_NPZ_MAGIC = b"PK\x03\x04"
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


@dataclass(frozen=True)
class RolloutVariances:
    """The variances of the successful episodes of a rollout file.

    Attributes:
        sigma2: `(M, A)` every step of every successful episode (zero padding included; the
            calibrator drops zeros).
        n_episodes: episodes in the file. n_success: successful ones.
        estimator_key: the identity key of the estimator the rollouts came from, if the file
            says (``checkpoint_hash`` is its deprecated alias).
        path: the file.
        estimator: the structured identity of that estimator, if the file records it.
    """

    sigma2: np.ndarray
    n_episodes: int
    n_success: int
    estimator_key: str | None
    path: Path
    estimator: EstimatorIdentity | None = None
    checkpoint_hash = CheckpointHashAlias()

    def sample_range(self, components: Sequence[int]) -> list[list[float]]:
        """Per component ``[min, max]`` of the positive samples (what `Thresholds` checks
        theta against); ``[0, 0]`` for a component without any."""
        out = []
        for col in self.columns(components):
            pos = col[col > 0.0]
            out.append([float(pos.min()), float(pos.max())] if pos.size else [0.0, 0.0])
        return out

    @property
    def n_components(self) -> int:
        return int(self.sigma2.shape[1])

    def columns(self, components: Sequence[int]) -> list[np.ndarray]:
        """One 1-D array per requested component (indices into the file's A components)."""
        for c in components:
            if not 0 <= int(c) < self.n_components:
                raise DatasetError(
                    f"{self.path}: component {c} does not exist; sigma2 has "
                    f"{self.n_components} components (0..{self.n_components - 1}). Fix: pass "
                    "--components with indices in that range."
                )
        return [np.ascontiguousarray(self.sigma2[:, int(c)]) for c in components]


def load_rollout_variances(path: str | Path) -> RolloutVariances:
    """Read `.npz` or HDF5, told apart by the file's first bytes (not its name).

    Raises:
        DatasetError: unreadable file, missing key, wrong shape, no successful episode; the
            message names the file, the key and the fix.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(8)
    except FileNotFoundError:
        raise DatasetError(f"{p}: file not found. Fix: check the path.") from None
    except OSError as exc:
        raise DatasetError(
            f"{p}: cannot read ({exc}). Fix: check the path and permissions."
        ) from None
    if head.startswith(_NPZ_MAGIC):
        return _load_npz(p)
    if head.startswith(_HDF5_MAGIC):
        return _load_hdf5(p)
    raise DatasetError(
        f"{p}: neither an .npz archive nor an HDF5 file (its first bytes are {head!r}; it may "
        "be truncated or another format). Fix: save the rollouts with numpy.savez or h5py in "
        "the layout of spec/CALIBRATION.md."
    )


def _success_array(p: Path, raw: Any, n_episodes: int | None, where: str) -> np.ndarray:
    s = np.asarray(raw)
    if s.ndim != 1 or (n_episodes is not None and s.shape[0] != n_episodes):
        want = f"({n_episodes},)" if n_episodes is not None else "(E,)"
        raise DatasetError(
            f"{p}: {where} has shape {s.shape}, expected {want} (one outcome per episode). "
            "Fix: store one bool per episode."
        )
    if s.dtype != np.bool_:
        if s.dtype.kind not in "iu" or not np.isin(s, (0, 1)).all():
            raise DatasetError(
                f"{p}: {where} has dtype {s.dtype} with values other than 0/1; expected bool. "
                "Fix: store success as a bool array."
            )
        s = s.astype(bool)
    return s


def _hash_value(raw: Any) -> str | None:
    value = raw.item() if isinstance(raw, np.ndarray) else raw
    if isinstance(value, bytes):
        value = value.decode("utf-8")
    return None if value is None or value == "" else str(value)


def _float_array(p: Path, raw: Any, key: str) -> np.ndarray:
    a = np.asarray(raw)
    if a.dtype.kind not in "fiu":
        raise DatasetError(
            f"{p}: {key} has dtype {a.dtype}; expected floating-point variances. Fix: store "
            "sigma2 as float32/float64."
        )
    return a.astype(np.float64, copy=False)


def _identity(p: Path, raw: Any, key: str | None) -> EstimatorIdentity | None:
    """The stored identity (JSON), checked against the stored hash."""
    text = _hash_value(raw)
    if text is None:
        return None
    try:
        ident = EstimatorIdentity.model_validate_json(text)
    except ValueError as exc:
        raise DatasetError(
            f"{p}: attribute {IDENTITY_ATTR!r} is not a valid estimator identity ({exc}). "
            "Fix: rerecord the rollouts (safechem-shield rollouts) or delete the attribute."
        ) from None
    if key is not None and ident.key() != key:
        raise DatasetError(
            f"{p}: {KEY_ATTR} {key!r} disagrees with {IDENTITY_ATTR} (key {ident.key()!r}); "
            "the file was edited. Fix: rerecord the rollouts."
        )
    return ident


def _finish(
    p: Path,
    rows: np.ndarray,
    n_ep: int,
    n_ok: int,
    h: str | None,
    ident: EstimatorIdentity | None = None,
) -> RolloutVariances:
    if n_ok == 0:
        raise DatasetError(
            f"{p}: no successful episodes (0 of {n_ep}); calibration uses the variances of "
            "successful rollouts only. Fix: record more rollouts, or check the success labels."
        )
    return RolloutVariances(rows, n_ep, n_ok, h or (ident.key() if ident else None), p, ident)


def _load_npz(p: Path) -> RolloutVariances:
    try:
        archive = np.load(p, allow_pickle=False)
    except Exception as exc:
        raise DatasetError(
            f"{p}: cannot read as .npz ({type(exc).__name__}: {exc}). Fix: regenerate it with "
            "numpy.savez."
        ) from None
    with archive as data:
        keys = sorted(data.files)
        for key in ("sigma2", "success"):
            if key not in data.files:
                raise DatasetError(
                    f"{p}: missing key {key!r} (found {keys}). Fix: save sigma2 (E, H, A) or "
                    "(N, A) with episode (N,), and success (E,) bool (spec/CALIBRATION.md)."
                )
        try:
            sigma2 = _float_array(p, data["sigma2"], "sigma2")
            success_raw = data["success"]
            episode = data["episode"] if "episode" in data.files else None
            name = KEY_ATTR if KEY_ATTR in data.files else OLD_KEY_ATTR
            ck = _hash_value(data[name]) if name in data.files else None
            ident = _identity(p, data[IDENTITY_ATTR], ck) if IDENTITY_ATTR in data.files else None
        except ValueError as exc:  # object arrays need pickle, which we refuse
            raise DatasetError(f"{p}: unreadable array ({exc}). Fix: save plain arrays.") from None
    if sigma2.ndim == 3:
        success = _success_array(p, success_raw, sigma2.shape[0], "success")
        rows = sigma2[success].reshape(-1, sigma2.shape[2])
        return _finish(p, rows, sigma2.shape[0], int(success.sum()), ck, ident)
    if sigma2.ndim == 2:
        if episode is None:
            raise DatasetError(
                f"{p}: sigma2 is flat {sigma2.shape} but the key 'episode' is missing. Fix: "
                "add episode (N,) int, the episode index of each row, or save sigma2 padded "
                "as (E, H, A)."
            )
        ep = np.asarray(episode)
        if ep.shape != (sigma2.shape[0],) or ep.dtype.kind not in "iu":
            raise DatasetError(
                f"{p}: episode has dtype {ep.dtype} and shape {ep.shape}; expected "
                f"({sigma2.shape[0]},) int (one index per row of sigma2)."
            )
        success = _success_array(p, success_raw, None, "success")
        if ep.size and (ep.min() < 0 or ep.max() >= success.size):
            raise DatasetError(
                f"{p}: episode indices span {int(ep.min())}..{int(ep.max())} but success has "
                f"{success.size} entries. Fix: index episodes 0..E-1 and store success (E,)."
            )
        rows = sigma2[success[ep]] if ep.size else sigma2[:0]
        return _finish(p, rows, success.size, int(success.sum()), ck, ident)
    raise DatasetError(
        f"{p}: sigma2 has shape {sigma2.shape}; expected (E, H, A) padded or (N, A) flat. "
        "Fix: see spec/CALIBRATION.md."
    )


@dataclass(frozen=True)
class HdfEpisode:
    """One episode group of a rollouts HDF5 file: its name, sigma2 `(T, A)`, outcome and
    the group's other attributes (the pipeline's ``length``, ``seed``, ``violation_kind``)."""

    name: str
    sigma2: np.ndarray
    success: bool
    attrs: dict[str, Any]


@dataclass(frozen=True)
class HdfRollouts:
    """A rollouts HDF5 file read: episodes in index order, the identity, the data attrs."""

    path: Path
    episodes: list[HdfEpisode]
    estimator_key: str | None
    estimator: EstimatorIdentity | None
    data_attrs: dict[str, Any]
    checkpoint_hash = CheckpointHashAlias()


def _episode_order(name: str) -> tuple[int, int | str]:
    # demo_10 after demo_9 (index order, as written), other names alphabetically after
    head, _, tail = name.rpartition("_")
    return (0, int(tail)) if head and tail.isdigit() else (1, name)


def _plain(value: Any) -> Any:
    value = value.item() if hasattr(value, "item") else value
    return value.decode("utf-8") if isinstance(value, bytes) else value


def read_rollouts_hdf5(path: str | Path) -> HdfRollouts:
    """Read every episode group ``data/<episode>`` (sigma2 + attr success) and the identity.

    Raises:
        DatasetError: the file, the group and the fix, for any missing or mis-shaped part.
    """
    import h5py  # a core dependency, but only this reader needs it

    p = Path(path)
    try:
        fh = h5py.File(p, "r")
    except Exception as exc:
        raise DatasetError(
            f"{p}: cannot open as HDF5 ({type(exc).__name__}: {exc}). Fix: check the file."
        ) from None
    with fh:
        if "data" not in fh or not isinstance(fh["data"], h5py.Group):
            raise DatasetError(
                f"{p}: missing group 'data' (found {sorted(fh.keys())}). Fix: store each "
                "episode as data/<episode>/sigma2 (T, A) with attr success."
            )
        data = fh["data"]
        ck = _stored_key(fh, data)
        ident = _identity(p, fh.attrs[IDENTITY_ATTR], ck) if IDENTITY_ATTR in fh.attrs else None
        episodes = [
            _read_episode(p, data[name], f"data/{name}", name)
            for name in sorted(data.keys(), key=_episode_order)
        ]
        data_attrs = {k: _plain(v) for k, v in data.attrs.items()}
    return HdfRollouts(p, episodes, ck or (ident.key() if ident else None), ident, data_attrs)


def _stored_key(fh: Any, data: Any) -> str | None:
    """The root's key (spec), under its name or its name before the rename; older pipeline
    files kept it on `data` (always under the old name)."""
    for name in (KEY_ATTR, OLD_KEY_ATTR):
        if name in fh.attrs:
            key = _hash_value(fh.attrs[name])
            if key is not None:
                return key
    return _hash_value(data.attrs[OLD_KEY_ATTR]) if OLD_KEY_ATTR in data.attrs else None


def _read_episode(p: Path, grp: Any, where: str, name: str) -> HdfEpisode:
    import h5py

    if not isinstance(grp, h5py.Group) or "sigma2" not in grp:
        raise DatasetError(f"{p}: {where} has no dataset 'sigma2'. Fix: write sigma2 (T, A) there.")
    if "success" not in grp.attrs:
        raise DatasetError(
            f"{p}: {where} has no attribute 'success'. Fix: set "
            f"f['{where}'].attrs['success'] = True/False."
        )
    ok = bool(
        _success_array(p, np.atleast_1d(grp.attrs["success"]), 1, f"{where}.attrs['success']")[0]
    )
    s = _float_array(p, grp["sigma2"][()], f"{where}/sigma2")
    attrs = {k: _plain(v) for k, v in grp.attrs.items()}
    return HdfEpisode(name, s, ok, attrs)


def write_rollouts_identity(
    fh: Any, estimator_key: str | None, estimator: EstimatorIdentity | None
) -> None:
    """Bind an open rollouts HDF5 file to its estimator (root attributes, spec §3)."""
    key = estimator.key() if estimator is not None else estimator_key
    if estimator is not None and estimator_key and estimator_key != key:
        raise DatasetError(
            f"estimator_key {estimator_key!r} disagrees with the estimator identity's key "
            f"{key!r}. Fix: pass the estimator's own identity."
        )
    fh.attrs[KEY_ATTR] = key or ""
    if estimator is not None:
        fh.attrs[IDENTITY_ATTR] = estimator.model_dump_json()


def _load_hdf5(p: Path) -> RolloutVariances:
    ro = read_rollouts_hdf5(p)
    if not ro.episodes:
        raise DatasetError(f"{p}: group 'data' holds no episodes. Fix: record rollouts.")
    width = ro.episodes[0].sigma2.shape[1] if ro.episodes[0].sigma2.ndim == 2 else None
    for ep in ro.episodes:
        s = ep.sigma2
        if s.ndim != 2 or s.shape[1] != width:
            want = f"(T, {width})" if width is not None else "(T, A)"
            raise DatasetError(
                f"{p}: data/{ep.name}/sigma2 has shape {s.shape}, expected {want}. Fix: every "
                "episode must have the same components."
            )
    rows = [ep.sigma2 for ep in ro.episodes if ep.success]
    stacked = np.concatenate(rows) if rows else np.zeros((0, width or 0))
    return _finish(p, stacked, len(ro.episodes), len(rows), ro.estimator_key, ro.estimator)
