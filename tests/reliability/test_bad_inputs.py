"""Malformed configs and files: every one is a clear SafechemError, nothing escapes uncaught.

Property-based (hypothesis): random JSON values for every exported model, random and truncated
bytes for every file the SDK reads (thresholds, checkpoints, datasets, rollouts logs).
"""

from __future__ import annotations

import importlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safechem_core.errors import (
    CalibrationError,
    CheckpointError,
    ConfigError,
    DatasetError,
    SafechemError,
)
from safechem_core.schema_export import EXPORTED_MODELS
from safechem_core.schemas import Thresholds, validate_model

SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.floats(allow_nan=True)
    | st.text(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def _model(ref: str) -> Any:
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


MODELS = [_model(ref) for ref in EXPORTED_MODELS]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
@SETTINGS
@given(data=st.data())
def test_random_documents_give_config_errors(model: Any, data: st.DataObject) -> None:
    """Random dicts over the model's own field names (and typos): valid or a ConfigError."""
    names = [*model.model_fields, "typo_field"]
    doc = data.draw(st.dictionaries(st.sampled_from(names), json_values, max_size=len(names)))
    try:
        validate_model(model, doc, source="fuzz.json")
    except ConfigError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.json: invalid") and "field" in msg
    if "typo_field" in doc:
        with pytest.raises(ConfigError, match="typo_field"):
            validate_model(model, doc, source="fuzz.json")


@SETTINGS
@given(blob=st.binary(max_size=300))
def test_random_bytes_as_thresholds_file(tmp_path: Path, blob: bytes) -> None:
    p = tmp_path / "thr.json"
    p.write_bytes(blob)
    try:
        Thresholds.load(p)
    except ConfigError as exc:
        assert "thr.json" in str(exc)


def _valid_thresholds_text() -> str:
    t = Thresholds(
        quantiles=[0.9, 0.95],
        components=[0, 1],
        theta=[[1.0, 2.0], [3.0, 4.0]],
        bandwidths=[0.1, 0.1],
        n_samples=[5, 5],
    )
    return json.dumps(t.model_dump(mode="json"))


@pytest.mark.parametrize("cut", [1, 10, 40, 80, -2])
def test_truncated_thresholds_file(tmp_path: Path, cut: int) -> None:
    p = tmp_path / "thr.json"
    p.write_text(_valid_thresholds_text()[:cut])
    with pytest.raises(ConfigError, match=r"thr.json: not valid JSON .* Fix: regenerate it"):
        Thresholds.load(p)


def _load_checkpoint(path: Path) -> Any:
    from safechem_core.ensemble import load_checkpoint

    return load_checkpoint(path)


def _read_dataset(path: Path) -> Any:
    from safechem_core.datasets import read_robomimic

    return read_robomimic(path)


def _read_rollout_log(path: Path) -> Any:
    from safechem_core.calibration.rollouts import load_rollout_variances

    return load_rollout_variances(path)


READERS = [
    ("ens.pt", _load_checkpoint, CheckpointError),
    ("demos.hdf5", _read_dataset, DatasetError),
    ("logs.npz", _read_rollout_log, SafechemError),
    ("logs.hdf5", _read_rollout_log, SafechemError),
]


@pytest.mark.parametrize(("name", "read", "error"), READERS, ids=[r[0] for r in READERS])
@SETTINGS
@given(blob=st.binary(min_size=0, max_size=2000))
def test_random_bytes_are_a_clear_error(
    tmp_path: Path, name: str, read: Any, error: type[Exception], blob: bytes
) -> None:
    p = tmp_path / name
    p.write_bytes(blob)
    with pytest.raises(error, match=re.escape(name)):
        read(p)


@SETTINGS
@given(
    st.lists(
        st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=6), min_size=1, max_size=7
    )
)
def test_calibrator_on_arbitrary_samples_is_valid_or_a_calibration_error(
    columns: list[list[float]],
) -> None:
    import safechem_core

    cal = safechem_core.create("calibrator", "kde")
    try:
        t = cal.calibrate([np.asarray(c, dtype=np.float64) for c in columns])
    except CalibrationError as exc:
        assert "component" in str(exc)
    else:
        assert np.all(np.diff(np.asarray(t.theta), axis=0) >= 0)
