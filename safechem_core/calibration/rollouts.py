"""Read saved per-step variances + outcomes (.npz or HDF5) for calibration (spec/CALIBRATION.md)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DatasetError

_NPZ_MAGIC = b"PK\x03\x04"
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


@dataclass(frozen=True)
class RolloutVariances:
    """The variances of the successful episodes of a rollout file.

    Attributes:
        sigma2: `(M, A)` every step of every successful episode (zero padding included; the
            calibrator drops zeros).
        n_episodes: episodes in the file. n_success: successful ones.
        checkpoint_hash: the estimator checkpoint the rollouts came from, if the file says.
        path: the file.
    """

    sigma2: np.ndarray
    n_episodes: int
    n_success: int
    checkpoint_hash: str | None
    path: Path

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


def _finish(p: Path, rows: np.ndarray, n_ep: int, n_ok: int, h: str | None) -> RolloutVariances:
    if n_ok == 0:
        raise DatasetError(
            f"{p}: no successful episodes (0 of {n_ep}); calibration uses the variances of "
            "successful rollouts only. Fix: record more rollouts, or check the success labels."
        )
    return RolloutVariances(rows, n_ep, n_ok, h, p)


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
            ck = _hash_value(data["checkpoint_hash"]) if "checkpoint_hash" in data.files else None
        except ValueError as exc:  # object arrays need pickle, which we refuse
            raise DatasetError(f"{p}: unreadable array ({exc}). Fix: save plain arrays.") from None
    if sigma2.ndim == 3:
        success = _success_array(p, success_raw, sigma2.shape[0], "success")
        rows = sigma2[success].reshape(-1, sigma2.shape[2])
        return _finish(p, rows, sigma2.shape[0], int(success.sum()), ck)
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
        return _finish(p, rows, success.size, int(success.sum()), ck)
    raise DatasetError(
        f"{p}: sigma2 has shape {sigma2.shape}; expected (E, H, A) padded or (N, A) flat. "
        "Fix: see spec/CALIBRATION.md."
    )


def _load_hdf5(p: Path) -> RolloutVariances:
    import h5py  # a core dependency, but only this reader needs it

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
        ck = _hash_value(fh.attrs["checkpoint_hash"]) if "checkpoint_hash" in fh.attrs else None
        rows: list[np.ndarray] = []
        n_ep = n_ok = 0
        width: int | None = None
        for name in sorted(fh["data"].keys()):
            grp = fh["data"][name]
            where = f"data/{name}"
            if not isinstance(grp, h5py.Group) or "sigma2" not in grp:
                raise DatasetError(
                    f"{p}: {where} has no dataset 'sigma2'. Fix: write sigma2 (T, A) there."
                )
            if "success" not in grp.attrs:
                raise DatasetError(
                    f"{p}: {where} has no attribute 'success'. Fix: set "
                    f"f['{where}'].attrs['success'] = True/False."
                )
            ok = bool(
                _success_array(
                    p, np.atleast_1d(grp.attrs["success"]), 1, f"{where}.attrs['success']"
                )[0]
            )
            s = _float_array(p, grp["sigma2"][()], f"{where}/sigma2")
            if s.ndim != 2 or (width is not None and s.shape[1] != width):
                want = f"(T, {width})" if width is not None else "(T, A)"
                raise DatasetError(
                    f"{p}: {where}/sigma2 has shape {s.shape}, expected {want}. Fix: every "
                    "episode must have the same components."
                )
            width = s.shape[1]
            n_ep += 1
            if ok:
                n_ok += 1
                rows.append(s)
        if width is None:
            raise DatasetError(f"{p}: group 'data' holds no episodes. Fix: record rollouts.")
    stacked = np.concatenate(rows) if rows else np.zeros((0, width))
    return _finish(p, stacked, n_ep, n_ok, ck)
