from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from safechem_core.uncertainty import ensemble_variance


def test_matches_population_variance() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(15, 4, 8))
    ref = np.array([[np.var(a[:, e, i]) for i in range(8)] for e in range(4)])
    np.testing.assert_allclose(ensemble_variance(a), ref, rtol=1e-12)


def test_single_member_is_zero() -> None:
    assert np.all(ensemble_variance(np.ones((1, 3, 8))) == 0.0)


@pytest.mark.parametrize("shape", [(5, 8), (0, 2, 8), (2, 3, 4, 5)])
def test_bad_shapes_raise(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match="member"):
        ensemble_variance(np.zeros(shape))


@settings(max_examples=40, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 6), st.integers(1, 3), st.integers(1, 8)),
        elements=st.floats(-10, 10),
    )
)
def test_invariant_to_member_order(a: np.ndarray) -> None:
    perm = np.random.default_rng(1).permutation(a.shape[0])
    np.testing.assert_allclose(ensemble_variance(a[perm]), ensemble_variance(a), atol=1e-9)
