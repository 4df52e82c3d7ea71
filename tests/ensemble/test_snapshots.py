"""Training snapshots (`snapshot_every`): complete checkpoints of every member mid-training."""

from __future__ import annotations

from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

pytestmark = pytest.mark.slow  # trains small ensembles: seconds each, outside the fast lane

from safechem_core.ensemble import BcRnnEnsemble, train_config, train_ensemble  # noqa: E402
from safechem_core.ensemble.checkpoint import load_checkpoint  # noqa: E402
from safechem_core.ensemble.train import snapshot_dir_for  # noqa: E402
from tests.ensemble.ensemble_helpers import write_synthetic  # noqa: E402

TINY = {
    "features": "raw",
    "hidden_dim": 8,
    "n_modes": 2,
    "n_members": 2,
    "steps_per_epoch": 3,
    "batch_size": 8,
    "seq_length": 6,
    "num_threads": 1,
    "lr_schedule": "constant",  # so that epoch e of a longer training is a shorter training
}
SEQ = dict(TINY, strategy="sequential")  # in this process (the quick preset spawns workers)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path, _ = write_synthetic(
        tmp_path_factory.mktemp("snap") / "d.hdf5", n_demos=16, length=12, n_valid=4
    )
    return path


def _tensors(path: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(path)[0].tensors


@pytest.mark.parametrize("strategy", ["sequential", "grouped"])
def test_a_snapshot_is_the_shorter_training(dataset: Path, tmp_path: Path, strategy: str) -> None:
    long = train_config("quick", **TINY, epochs=4, snapshot_every=2, strategy=strategy)
    res = train_ensemble(dataset, long, tmp_path / "long.pt")
    assert res.snapshots == [snapshot_dir_for(tmp_path / "long.pt") / "epoch_0002.pt"]
    short = train_config("quick", **TINY, epochs=2, strategy=strategy)
    train_ensemble(dataset, short, tmp_path / "short.pt")
    snap, ref, final = (
        _tensors(p) for p in (res.snapshots[0], tmp_path / "short.pt", tmp_path / "long.pt")
    )
    assert set(snap) == set(ref)
    for name in ref:
        torch.testing.assert_close(snap[name], ref[name], rtol=1e-5, atol=1e-6)
    assert not torch.equal(snap["head_w"], final["head_w"])  # it is not the final weights
    meta = load_checkpoint(res.snapshots[0])[0].meta
    assert meta["snapshot_epoch"] == 2
    assert [row["epoch"] for row in meta["final"]] == [2, 2]  # each member's row at epoch 2
    BcRnnEnsemble.load(res.snapshots[0], device="cpu")  # loads like any checkpoint


def test_every_strategy_keeps_the_same_snapshots(dataset: Path, tmp_path: Path) -> None:
    cfg = dict(TINY, epochs=3, snapshot_every=1)
    seq = train_ensemble(
        dataset, train_config("quick", **cfg, strategy="sequential"), tmp_path / "s.pt"
    )
    grp = train_ensemble(
        dataset, train_config("quick", **cfg, strategy="grouped"), tmp_path / "g.pt"
    )
    assert [p.name for p in seq.snapshots] == ["epoch_0001.pt", "epoch_0002.pt"]
    for a, b in zip(seq.snapshots, grp.snapshots):
        ta, tb = _tensors(a), _tensors(b)
        for name in ta:
            torch.testing.assert_close(ta[name], tb[name], rtol=1e-4, atol=1e-5)


def test_retraining_without_snapshots_removes_the_old_ones(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "e.pt"
    first = train_ensemble(dataset, train_config("quick", **SEQ, epochs=2, snapshot_every=1), out)
    assert len(first.snapshots) == 1 and first.snapshots[0].is_file()
    again = train_ensemble(dataset, train_config("quick", **SEQ, epochs=2), out)
    assert again.snapshots == []
    assert list(snapshot_dir_for(out).glob("epoch_*.pt")) == []


def test_snapshot_every_is_validated() -> None:
    from safechem_core.errors import ConfigError

    with pytest.raises(ConfigError, match="snapshot_every"):
        train_config("quick", snapshot_every=0)
