"""Datasets are validated before anything trains on them: finite values, bounded demo counts."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

import safechem_core.datasets.robomimic as rm
from safechem_core.datasets import Episode, check_finite, read_robomimic, write_robomimic
from safechem_core.errors import DatasetError


def _file(tmp_path: Path, n: int = 4) -> Path:
    rng = np.random.default_rng(1)
    eps = [
        Episode(f"demo_{i}", rng.normal(size=(5, 29)), rng.normal(size=(5, 8))) for i in range(n)
    ]
    return write_robomimic(tmp_path / "d.hdf5", eps, {"simulator": "synthetic"})


@pytest.mark.parametrize(("key", "value"), [("actions", np.nan), ("obs/goal_pos", -np.inf)])
def test_non_finite_values_are_refused_with_the_place(
    tmp_path: Path, key: str, value: float
) -> None:
    path = _file(tmp_path)
    with h5py.File(path, "a") as fh:
        arr = fh[f"data/demo_2/{key}"][()]
        arr[3, 0] = value
        fh[f"data/demo_2/{key}"][...] = arr
    block = key.split("/")[0]
    with pytest.raises(DatasetError, match=rf"demo 'demo_2' {block}\[3, \d+\] = -?(nan|inf).*Fix"):
        read_robomimic(path)


def test_demo_count_bound_is_in_the_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _file(tmp_path, n=4)
    monkeypatch.setattr(rm, "MAX_DEMOS", 3)
    with pytest.raises(DatasetError, match="4 demos exceed the bound 3"):
        read_robomimic(path)
    assert len(read_robomimic(path, demos=["demo_0", "demo_1"]).episodes) == 2


def test_in_memory_datasets_are_checked_too(tmp_path: Path) -> None:
    ds = read_robomimic(_file(tmp_path))
    check_finite(ds)
    ds.episodes[1].actions[0, 7] = np.nan
    with pytest.raises(DatasetError, match=r"demo 'demo_1' actions\[0, 7\] = nan"):
        check_finite(ds)
