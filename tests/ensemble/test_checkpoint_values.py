"""Checkpoints refuse NaN / inf / wrong-dtype weights at save and at load; the estimator's
identity is a structured record whose key is the estimator_key string older files store alone."""

from __future__ import annotations

from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from safechem_core.ensemble.checkpoint import (  # noqa: E402
    FORMAT,
    FORMAT_VERSION,
    EnsembleCheckpoint,
    _config_json,
    _meta_json,
    content_hash,
    load_checkpoint,
)
from safechem_core.ensemble.estimator import BcRnnEnsemble  # noqa: E402
from safechem_core.errors import CheckpointError  # noqa: E402
from safechem_core.schemas import EstimatorIdentity, Thresholds  # noqa: E402
from tests.ensemble.ensemble_helpers import random_checkpoint  # noqa: E402


def _poisoned(value: float) -> EnsembleCheckpoint:
    ckpt, _ = random_checkpoint()
    tensors = dict(ckpt.tensors)
    tensors["w0"] = tensors["w0"].clone()
    tensors["w0"][0, 1, 2] = value
    return EnsembleCheckpoint(ckpt.config, tensors, ckpt.meta)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_save_refuses_non_finite_weights(tmp_path: Path, value: float) -> None:
    with pytest.raises(CheckpointError, match=r"tensor 'w0' holds 1 NaN/inf .*index \(0, 1, 2\)"):
        _poisoned(value).save(tmp_path / "bad.pt")
    assert not (tmp_path / "bad.pt").exists()


def test_save_refuses_wrong_dtype(tmp_path: Path) -> None:
    ckpt, _ = random_checkpoint()
    tensors = dict(ckpt.tensors, head_b=ckpt.tensors["head_b"].double())
    with pytest.raises(CheckpointError, match=r"'head_b' has dtype torch.float64.*float32"):
        EnsembleCheckpoint(ckpt.config, tensors, ckpt.meta).save(tmp_path / "bad.pt")


def _write_raw(path: Path, ckpt: EnsembleCheckpoint) -> None:
    """Write a payload with a correct content hash but no validation (a foreign writer)."""
    cj, mj = _config_json(ckpt.config), _meta_json(ckpt.meta)
    torch.save(
        {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "config": cj,
            "meta": mj,
            "content_hash": content_hash(cj, mj, ckpt.tensors),
            "tensors": ckpt.tensors,
        },
        path,
    )


def test_load_refuses_non_finite_weights(tmp_path: Path) -> None:
    path = tmp_path / "nan.pt"
    _write_raw(path, _poisoned(float("nan")))
    with pytest.raises(CheckpointError, match=r"nan.pt: tensor 'w0' holds 1 NaN/inf.*retrain"):
        load_checkpoint(path)


def test_identity_is_structured_and_keys_like_before() -> None:
    ckpt, _ = random_checkpoint()
    digest = ckpt.content_hash
    full = BcRnnEnsemble(ckpt, digest, device="cpu")
    assert full.identity.content_hash == digest and full.estimator_key == digest
    assert full.identity.members == full.identity.n_members_total == ckpt.n_members
    part = BcRnnEnsemble(ckpt, digest, device="cpu", members=1, precision="bfloat16")
    assert part.estimator_key == f"{digest}+members=1+bfloat16"  # the legacy string form
    assert part.identity.precision == "bfloat16" and part.identity.features is not None
    # thresholds bound to the full ensemble name the fields that differ
    th = Thresholds(
        quantiles=[0.9], components=[0], theta=[[1e-3]], n_samples=[5], estimator=full.identity
    )
    assert th.estimator_key == digest  # the key is filled for older readers
    th.check_checkpoint(full.identity)
    with pytest.raises(CheckpointError, match=r"members: \d+ vs 1.*precision: 'float32' vs"):
        th.check_checkpoint(part.identity)
    with pytest.raises(CheckpointError, match=r"\+members=1\+bfloat16"):
        th.check_checkpoint(part.estimator_key)  # today's Shield passes the string
    # an old file (string only) still binds through the key
    old = Thresholds(
        quantiles=[0.9],
        components=[0],
        theta=[[1e-3]],
        n_samples=[5],
        estimator_key=part.estimator_key,
    )
    old.check_checkpoint(part.identity)
    assert EstimatorIdentity.model_validate(part.identity.model_dump()) == part.identity


def test_training_refuses_an_in_memory_dataset_with_nan(tmp_path: Path) -> None:
    import numpy as np

    from safechem_core.datasets import Episode, RobomimicDataset
    from safechem_core.ensemble.config import train_config
    from safechem_core.ensemble.train import train_ensemble
    from safechem_core.errors import DatasetError

    rng = np.random.default_rng(0)
    eps = [
        Episode(f"demo_{i}", rng.normal(size=(6, 29)), rng.normal(size=(6, 8))) for i in range(4)
    ]
    eps[2].obs[1, 3] = np.inf
    ds = RobomimicDataset(path=tmp_path / "mem.hdf5", episodes=eps, env_args={}, masks={})
    cfg = train_config("quick", n_members=2, hidden_dim=8, n_modes=2, seq_length=4)
    with pytest.raises(DatasetError, match=r"demo 'demo_2' obs\[1, 3\] = inf"):
        train_ensemble(ds, cfg, tmp_path / "out.pt", progress=False)
    assert not (tmp_path / "out.pt").exists()
