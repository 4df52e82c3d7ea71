"""The Shield refuses thresholds bound to nothing when its estimator is bound, unless told why."""

from __future__ import annotations

import logging

import numpy as np
import pytest

import safechem_core as sc
from safechem_core.errors import CheckpointError
from safechem_core.shield import Shield


def _parts():  # type: ignore[no-untyped-def]
    est = sc.create("estimator", "toy", n_members=3)
    est.estimator_key = "a" * 64  # a bound estimator (a real checkpoint has its hash)
    th = sc.create("calibrator", "kde").calibrate(
        np.random.default_rng(0).gamma(2.0, 1e-5, (400, 7))
    )
    assert th.estimator_key is None
    return est, sc.create("switcher", "peak-window"), sc.create("backup", "toy"), th


def test_unbound_thresholds_are_refused_by_a_bound_estimator(host) -> None:
    est, sw, backup, th = _parts()
    with pytest.raises(CheckpointError, match="name no estimator"):
        Shield(est, sw, backup, th)


def test_an_explicit_override_is_accepted_and_logged(host, caplog) -> None:
    est, sw, backup, th = _parts()
    with caplog.at_level(logging.WARNING):
        Shield(est, sw, backup, th, allow_unbound_thresholds="calibrated by hand on the toy")
    assert "calibrated by hand on the toy" in caplog.text
