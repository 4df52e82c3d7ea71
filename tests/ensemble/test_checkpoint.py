"""Checkpoints round-trip bit-exactly and bad files are refused with a clear message."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import safechem_core  # noqa: E402
from safechem_core.ensemble.checkpoint import (  # noqa: E402
    FORMAT,
    EnsembleCheckpoint,
    content_hash,
    load_checkpoint,
)
from safechem_core.ensemble.estimator import BcRnnEnsemble  # noqa: E402
from safechem_core.errors import CheckpointError, ConfigError  # noqa: E402
from safechem_core.testing import check_estimator  # noqa: E402
from tests.ensemble.ensemble_helpers import random_checkpoint  # noqa: E402


def _outputs(est: BcRnnEnsemble, steps: int = 5) -> np.ndarray:
    rng = np.random.default_rng(7)
    est.reset(3)
    return np.stack([est.predict(rng.normal(size=(3, 29))).member_actions for _ in range(steps)])


def test_round_trip_is_bit_exact(tmp_path: Path) -> None:
    ckpt, _ = random_checkpoint()
    first = tmp_path / "a.pt"
    digest = ckpt.save(first)
    loaded, digest_loaded = load_checkpoint(first)
    assert digest_loaded == digest == ckpt.content_hash
    for name, value in ckpt.tensors.items():
        assert torch.equal(loaded.tensors[name], value), name
    assert loaded.config == ckpt.config and loaded.meta == ckpt.meta
    second = tmp_path / "b.pt"
    assert loaded.save(second) == digest
    a = BcRnnEnsemble(ckpt, digest, device="cpu")
    b = BcRnnEnsemble.load(second, device="cpu")
    np.testing.assert_array_equal(_outputs(a), _outputs(b))
    assert b.estimator_key == digest


def test_hash_covers_every_tensor_and_the_config() -> None:
    ckpt, _ = random_checkpoint()
    base = ckpt.content_hash
    bumped = dict(ckpt.tensors)
    bumped["head_b"] = bumped["head_b"].clone()
    bumped["head_b"][0, 0] += 1e-7
    assert EnsembleCheckpoint(ckpt.config, bumped, ckpt.meta).content_hash != base
    other_cfg = ckpt.config.model_copy(update={"lr": 0.5})
    assert EnsembleCheckpoint(other_cfg, ckpt.tensors, ckpt.meta).content_hash != base


def test_truncated_file_is_refused(checkpoint_file: Path, tmp_path: Path) -> None:
    data = checkpoint_file.read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated, corrupted") as err:
        load_checkpoint(cut)
    assert str(cut) in str(err.value)


def test_random_bytes_are_refused(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(CheckpointError, match="cannot be read as a torch checkpoint"):
        load_checkpoint(junk)


def test_foreign_torch_file_is_refused(tmp_path: Path) -> None:
    foreign = tmp_path / "linear.pt"
    torch.save(torch.nn.Linear(3, 2).state_dict(), foreign)
    with pytest.raises(CheckpointError, match=f"not a {FORMAT} checkpoint"):
        load_checkpoint(foreign)


def test_pickled_objects_are_refused_by_weights_only(tmp_path: Path) -> None:
    module = tmp_path / "module.pt"
    torch.save({"format": FORMAT, "net": torch.nn.Linear(3, 2)}, module)
    with pytest.raises(CheckpointError, match="weights_only=True"):
        load_checkpoint(module)


def _resave(path: Path, payload: dict, tmp_path: Path, name: str) -> Path:
    out = tmp_path / name
    torch.save(payload, out)
    return out


def test_modified_tensor_is_a_hash_mismatch(checkpoint_file: Path, tmp_path: Path) -> None:
    payload = torch.load(checkpoint_file, weights_only=True)
    payload["tensors"]["w0"][0, 0, 0] += 1.0
    bad = _resave(checkpoint_file, payload, tmp_path, "tampered.pt")
    with pytest.raises(CheckpointError, match="content hash mismatch"):
        load_checkpoint(bad)


def test_wrong_structure_from_another_ensemble_is_refused(
    checkpoint_file: Path, tmp_path: Path
) -> None:
    # member tensors of a 32-unit ensemble under a 16-unit config, with a consistent hash
    payload = torch.load(checkpoint_file, weights_only=True)
    other, _ = random_checkpoint(hidden=32)
    payload["tensors"]["w1"] = other.tensors["w1"]
    payload["content_hash"] = content_hash(payload["config"], payload["meta"], payload["tensors"])
    bad = _resave(checkpoint_file, payload, tmp_path, "mixed.pt")
    with pytest.raises(CheckpointError, match=r"tensor 'w1' has shape .* mixes two ensembles"):
        load_checkpoint(bad)
    payload = torch.load(checkpoint_file, weights_only=True)
    del payload["tensors"]["head_b"]
    payload["content_hash"] = content_hash(payload["config"], payload["meta"], payload["tensors"])
    with pytest.raises(CheckpointError, match=r"missing \['head_b'\]"):
        load_checkpoint(_resave(checkpoint_file, payload, tmp_path, "missing.pt"))


def test_future_format_and_missing_file(checkpoint_file: Path, tmp_path: Path) -> None:
    payload = torch.load(checkpoint_file, weights_only=True)
    payload["format_version"] = 99
    with pytest.raises(CheckpointError, match="format_version 99"):
        load_checkpoint(_resave(checkpoint_file, payload, tmp_path, "v99.pt"))
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "absent.pt")


def test_metadata_is_plain_json(checkpoint_file: Path) -> None:
    payload = torch.load(checkpoint_file, weights_only=True)
    assert json.loads(payload["meta"])["n_members"] == 3
    assert json.loads(payload["config"])["hidden_dim"] == 16


def test_create_through_the_registry(host: object, checkpoint_file: Path) -> None:
    est = safechem_core.create(
        "estimator", "bc-rnn-ensemble", checkpoint=str(checkpoint_file), members=2, device="cpu"
    )
    assert isinstance(est, BcRnnEnsemble) and est.n_members == 2
    mixed = safechem_core.create(
        "estimator",
        "bc-rnn-ensemble",
        checkpoint=str(checkpoint_file),
        action_mode="mixture_mean",
        device="cpu",
    )
    assert mixed.estimator_key.endswith("+mixture_mean")
    fast = safechem_core.create(
        "estimator", "bc-rnn-ensemble", checkpoint=str(checkpoint_file), precision="bfloat16"
    )
    assert fast.precision == "bfloat16" and fast.estimator_key.endswith("+bfloat16")
    small = safechem_core.create(
        "estimator", "bc-rnn-ensemble", checkpoint=str(checkpoint_file), precision="int8"
    )
    assert small.precision == "int8" and small.estimator_key.endswith("+int8")
    with pytest.raises(ConfigError, match="precision"):
        safechem_core.create(
            "estimator", "bc-rnn-ensemble", checkpoint=str(checkpoint_file), precision="fp8"
        )
    with pytest.raises(ConfigError, match="members=9 but the checkpoint holds 3"):
        safechem_core.create(
            "estimator", "bc-rnn-ensemble", checkpoint=str(checkpoint_file), members=9
        )
    with pytest.raises(ConfigError, match="action_mode"):
        safechem_core.create(
            "estimator", "bc-rnn-ensemble", checkpoint=str(checkpoint_file), action_mode="x"
        )


@pytest.mark.parametrize(
    ("members", "precision", "vote"),
    [(1, "float32", None), (3, "float32", None), (3, "bfloat16", None), (3, "int8", None),
     (3, "float32", 0.045)],  # the last: the gripper read as the members' vote
)  # fmt: skip
def test_conformance_kit(
    checkpoint_file: Path, members: int, precision: str, vote: float | None
) -> None:
    check_estimator(
        lambda: BcRnnEnsemble.load(
            checkpoint_file,
            members=members,
            device="cpu",
            precision=precision,  # type: ignore[arg-type]
            gripper_vote_m=vote,
        )
    )
