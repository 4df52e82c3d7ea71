"""Thresholds bound for real: unbound ones refused by a bound estimator unless overridden
(logged), theta far outside its calibration samples refused, old files still load."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from safechem_core.errors import CheckpointError, ConfigError
from safechem_core.schemas import THETA_MAX, EstimatorIdentity, Thresholds


def _th(**kw: object) -> Thresholds:
    data: dict[str, object] = dict(
        quantiles=[0.9, 0.99],
        components=[0, 1],
        theta=[[1e-3, 2e-3], [3e-3, 4e-3]],
        n_samples=[10, 12],
    )
    data.update(kw)
    return Thresholds(**data)  # type: ignore[arg-type]


def test_unbound_thresholds_refused_by_a_bound_estimator() -> None:
    th = _th()
    with pytest.raises(CheckpointError, match=r"estimator_key: null.*Fix:.*allow_unbound"):
        th.check_checkpoint("ab" * 32)
    th.check_checkpoint(None)  # an estimator without identity (toy doubles) still works


def test_unbound_override_is_explicit_and_logged(caplog: pytest.LogCaptureFixture) -> None:
    with pytest.raises(ConfigError, match="say why"):
        _th().allow_unbound("  ")
    th = _th().allow_unbound("calibrated by hand on bench rollouts")
    with caplog.at_level(logging.WARNING, logger="safechem.thresholds"):
        th.check_checkpoint("ab" * 32)
        _th().check_checkpoint("cd" * 32, allow_unbound="ticket 42")
    msgs = [r.getMessage() for r in caplog.records]
    assert any("override: calibrated by hand" in m and "abab" in m for m in msgs)
    assert any("ticket 42" in m for m in msgs)


def test_shield_refuses_unbound_thresholds_for_a_bound_estimator(host: object) -> None:
    from safechem_core import create
    from safechem_core.shield import Shield

    est = create("estimator", "toy-risky")
    assert est.estimator_key
    th = Thresholds(
        quantiles=[0.95], components=list(range(7)), theta=[[1e-4] * 7], n_samples=[5] * 7
    )
    sw, backup = create("switcher", "peak-window"), create("backup", "toy")
    with pytest.raises(CheckpointError, match="name no estimator"):
        Shield(est, sw, backup, th)
    Shield(est, sw, backup, th.allow_unbound("test: toy thresholds"))


@pytest.mark.parametrize("theta", [1e300, THETA_MAX * 10])
def test_theta_that_disables_the_shield_is_refused_at_load(tmp_path: Path, theta: float) -> None:
    data = _th().model_dump(mode="json")
    data["theta"][1][0] = theta
    p = tmp_path / "t.json"
    p.write_text(json.dumps(data))
    with pytest.raises(
        ConfigError,
        match=r"theta\[1\]\[0\] \(q=0.99, component 0\).*never "
        r"switch.*Fix: recalibrate",
    ):
        Thresholds.load(p)


def test_theta_orders_of_magnitude_outside_the_samples_is_refused() -> None:
    rng = [[1e-5, 1e-2], [1e-5, 1e-2]]
    _th(sample_range=rng)  # inside: fine
    with pytest.raises(ValueError, match=r"orders of magnitude outside.*\[1e-05, 0.01\]"):
        _th(sample_range=rng, theta=[[1e-3, 2e-3], [3e-3, 50.0]])
    with pytest.raises(ValueError, match="orders of magnitude outside"):
        _th(sample_range=rng, theta=[[1e-9, 2e-3], [3e-3, 4e-3]])
    with pytest.raises(ValueError, match="one per component"):
        _th(sample_range=rng[:1])


def test_old_files_load_and_bind_through_the_key(tmp_path: Path) -> None:
    old = {  # a file from before estimator / sample_range existed
        "schema_version": 1,
        "quantiles": [0.95],
        "components": [0],
        "theta": [[0.01]],
        "bandwidths": [0.001],
        "n_samples": [40],
        "method": "exact",
        "checkpoint_hash": "ff" * 32 + "+members=5",
        "window": 10,
        "n_peaks": 8,
    }
    p = tmp_path / "old.json"
    p.write_text(json.dumps(old))
    th = Thresholds.load(p)
    assert th.estimator is None and th.sample_range is None
    ident = EstimatorIdentity(
        content_hash="ff" * 32, members=5, n_members_total=15, hidden_reset=16, seq_length=16
    )
    th.check_checkpoint(ident)
    th.check_checkpoint(ident.key())
    other = ident.model_copy(update={"members": 10})
    with pytest.raises(CheckpointError, match=r"\+members=5 but this estimator is .*\+members=10"):
        th.check_checkpoint(other)


def test_identity_and_hash_must_agree() -> None:
    ident = EstimatorIdentity(
        content_hash="aa", members=2, n_members_total=2, hidden_reset=None, seq_length=16
    )
    assert ident.key() == "aa+hidden_reset=never"
    assert _th(estimator=ident).estimator_key == ident.key()
    with pytest.raises(ValueError, match="disagrees with the estimator identity"):
        _th(estimator=ident, estimator_key="bb")
    assert np.isfinite(THETA_MAX)
