"""Schemas: validation messages, and the committed JSON Schemas match the models."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from safechem_core.errors import CheckpointError, ConfigError
from safechem_core.schema_export import render, schemas
from safechem_core.schemas import SwitcherConfig, Thresholds

SPEC = Path(__file__).resolve().parents[2] / "spec" / "schemas"


def _thresholds(**kw: object) -> Thresholds:
    data = dict(
        quantiles=[0.9, 0.99],
        components=[0, 1],
        theta=[[1.0, 2.0], [3.0, 4.0]],
        bandwidths=[0.1, 0.2],
        n_samples=[10, 12],
        estimator_key="ab" * 32,
    )
    data.update(kw)
    return Thresholds(**data)  # type: ignore[arg-type]


def test_committed_schemas_match_models() -> None:
    current = schemas()
    committed = {p.name for p in SPEC.glob("*.json")}
    assert committed == set(current), (
        "spec/schemas/ is out of date: run `python scripts/export_schemas.py`"
    )
    for name, schema in current.items():
        assert (SPEC / name).read_text() == render(schema), (
            f"spec/schemas/{name} drifted from its model: run `python scripts/export_schemas.py`"
        )


def test_thresholds_round_trip(tmp_path: Path) -> None:
    t = _thresholds()
    t.save(tmp_path / "t.json")
    assert Thresholds.load(tmp_path / "t.json") == t
    assert list(t.theta_for(0.99)) == [3.0, 4.0]
    with pytest.raises(ConfigError, match=r"q=0.95 was not calibrated.*\[0.9, 0.99\]"):
        t.theta_for(0.95)


def test_thresholds_shape_errors() -> None:
    with pytest.raises(ValueError, match="theta must be 2 rows"):
        _thresholds(theta=[[1.0, 2.0]])
    with pytest.raises(ValueError, match="strictly increasing"):
        _thresholds(quantiles=[0.99, 0.9])


def test_checkpoint_mismatch_refused() -> None:
    t = _thresholds()
    t.check_checkpoint("ab" * 32)
    with pytest.raises(CheckpointError, match="recalibrate"):
        t.check_checkpoint("cd" * 32)


def test_load_errors_name_file_and_field(tmp_path: Path) -> None:
    p = tmp_path / "t.json"
    p.write_text('{"quantiles": [0.9')
    with pytest.raises(ConfigError, match=r"t.json: not valid JSON .*truncated"):
        Thresholds.load(p)
    data = _thresholds().model_dump()
    data["thetta"] = data.pop("theta")
    p.write_text(json.dumps(data))
    with pytest.raises(
        ConfigError, match=r"(?s)field 'theta' is missing.*field 'thetta'.*Fix: remove it"
    ):
        Thresholds.load(p)
    with pytest.raises(ConfigError, match="file not found"):
        Thresholds.load(tmp_path / "nope.json")


def test_switcher_config_rejects_unreachable_peaks() -> None:
    with pytest.raises(ValueError, match="n_peaks=12 can never be reached"):
        SwitcherConfig(window=10, n_peaks=12)


def test_published_schema_accepts_real_records_and_rejects_typos() -> None:
    """Tools in other languages validate with spec/schemas/*.json: it must agree with pydantic."""
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((SPEC / "Thresholds.json").read_text())
    record = _thresholds().model_dump(mode="json")
    jsonschema.validate(record, schema)
    with pytest.raises(jsonschema.ValidationError, match="thetta"):
        jsonschema.validate({**record, "thetta": record["theta"]}, schema)


def test_thresholds_written_before_the_calibrator_field_still_load(tmp_path: Path) -> None:
    """A file from before `calibrator` / `false_alarm` existed reads as a KDE record."""
    old = {
        "schema_version": 1,
        "quantiles": [0.9],
        "components": [0],
        "theta": [[1.0]],
        "bandwidths": [0.1],
        "n_samples": [5],
        "method": "exact",
        "estimator_key": None,
        "window": None,
        "n_peaks": None,
    }
    (tmp_path / "old.json").write_text(json.dumps(old))
    t = Thresholds.load(tmp_path / "old.json")
    assert t.calibrator == "kde" and t.bandwidths == [0.1] and t.false_alarm is None


def test_thresholds_without_bandwidths_and_with_a_bound() -> None:
    bound = {
        "alpha": [0.1, 0.01],
        "min_components": 2,
        "window": 10,
        "burn_in": 0,
        "n_fit_episodes": 20,
        "n_conformal_episodes": 200,
        "tau": [1.0, 2.0],
        "scales": [1.0, 2.0],
        "statement": "s",
    }
    t = _thresholds(bandwidths=None, calibrator="conformal", false_alarm=bound)
    assert t.bandwidths is None and t.false_alarm is not None
    with pytest.raises(ValueError, match="bandwidths must have 2 entries"):
        _thresholds(bandwidths=[0.1])
    with pytest.raises(ValueError, match=r"false_alarm\.scales must have 2 entries"):
        _thresholds(false_alarm={**bound, "scales": [1.0]})
    with pytest.raises(ValueError, match=r"false_alarm\.alpha and \.tau must have 2 entries"):
        _thresholds(false_alarm={**bound, "tau": [1.0]})
