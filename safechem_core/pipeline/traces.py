"""Per-step records of held-out test episodes (the ensemble alone), for the detector metrics.

The evaluation's ensemble-alone cells run on seeds disjoint from the calibration rollouts
(`PipelineConfig` checks it); each writes, beside its result, ``<cell_id>.traces.npz`` with
every episode's sigma2 (all action components, float64: the switchers replay exactly what the
Shield saw), observation (float32) and outcome. Episodes are concatenated along time;
``offsets`` `(E + 1,)` delimit them.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import DatasetError
from .runner import EpisodeResult

TRACES_SUFFIX = ".traces.npz"


@dataclass(frozen=True)
class TestTraces:
    """Held-out episodes of one (simulator, task, size), all groups together.

    Attributes:
        seed, success, violation, length: `(E,)` per episode.
        sigma2: per episode `(T_e, A)`; obs: per episode `(T_e, 29)` (None when not recorded).
    """

    seed: np.ndarray
    success: np.ndarray
    violation: np.ndarray
    length: np.ndarray
    sigma2: list[np.ndarray]
    obs: list[np.ndarray]

    @property
    def n_episodes(self) -> int:
        return int(self.seed.size)

    def padded_sigma2(self, components: Sequence[int]) -> np.ndarray:
        """`(E, T_max, len(components))`, zero past each episode's end."""
        t_max = int(self.length.max()) if self.length.size else 0
        out = np.zeros((self.n_episodes, t_max, len(components)))
        for e, s in enumerate(self.sigma2):
            out[e, : s.shape[0]] = s[:, list(components)]
        return out

    def padded_obs(self) -> np.ndarray:
        """`(E, T_max, 29)`, each episode's last observation repeated past its end."""
        t_max = int(self.length.max()) if self.length.size else 0
        dim = self.obs[0].shape[1] if self.obs else 29
        out = np.zeros((self.n_episodes, t_max, dim))
        for e, o in enumerate(self.obs):
            out[e, : o.shape[0]] = o
            if 0 < o.shape[0] < t_max:
                out[e, o.shape[0] :] = o[-1]
        return out


def write_traces(path: str | os.PathLike[str], episodes: Sequence[EpisodeResult]) -> Path:
    """Write the recorded `episodes` (run with ``record=True``) atomically to `path`."""
    for ep in episodes:
        if ep.sigma2 is None or ep.obs is None:
            raise DatasetError(
                f"episode seed {ep.seed} has no recorded sigma2/obs. Fix: run the episodes "
                "with run_episodes(..., record=True)."
            )
    lengths = np.array([ep.obs.shape[0] for ep in episodes if ep.obs is not None], np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    arrays = {
        "seed": np.array([ep.seed for ep in episodes], dtype=np.int64),
        "success": np.array([ep.success for ep in episodes], dtype=bool),
        "violation": np.array([ep.violation_kind is not None for ep in episodes], dtype=bool),
        "length": np.array([ep.length for ep in episodes], dtype=np.int64),
        "offsets": offsets,
        "sigma2": np.concatenate([np.asarray(ep.sigma2, np.float64) for ep in episodes])
        if episodes
        else np.zeros((0, 8)),
        "obs": np.concatenate([np.asarray(ep.obs, np.float32) for ep in episodes])
        if episodes
        else np.zeros((0, 29), np.float32),
    }
    target = Path(path)
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    return target


def load_traces(paths: Sequence[str | os.PathLike[str]]) -> TestTraces:
    """Read and concatenate traces files (e.g. the seed groups of one row)."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("seed", "success", "violation", "length")}
    sigma2: list[np.ndarray] = []
    obs: list[np.ndarray] = []
    for p in paths:
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, KeyError) as exc:
            raise DatasetError(
                f"{p}: not a traces file ({exc}). Fix: rerun the evaluation."
            ) from exc
        off = data["offsets"]
        for k in parts:
            parts[k].append(data[k])
        for e in range(off.size - 1):
            sigma2.append(data["sigma2"][off[e] : off[e + 1]])
            obs.append(data["obs"][off[e] : off[e + 1]].astype(np.float64))
    return TestTraces(
        seed=np.concatenate(parts["seed"]) if paths else np.zeros(0, np.int64),
        success=np.concatenate(parts["success"]) if paths else np.zeros(0, bool),
        violation=np.concatenate(parts["violation"]) if paths else np.zeros(0, bool),
        length=np.concatenate(parts["length"]) if paths else np.zeros(0, np.int64),
        sigma2=sigma2,
        obs=obs,
    )
