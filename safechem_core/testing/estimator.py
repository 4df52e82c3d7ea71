"""`check_estimator`: the contract every `UncertaintyEstimator` plugin must meet.

It reads the attributes `UncertaintyEstimator` declares: `n_members` (an int >= 1: the shape of
`member_actions`), `action_dim` (8), `estimator_key` (str or None; read through
`estimator_key_of`, so an estimator that sets only its old name `checkpoint_hash` passes with a
`DeprecationWarning`) and `identity` (an `EstimatorIdentity` whose `key()` is `estimator_key`,
or None); then `reset(n_envs)`,
`reset(mask=...)` and `predict(obs)` on smooth random observations: shapes, finiteness, `sigma2`
the members' variance and `action` their mean, determinism after reset and across instances,
a masked reset restarting exactly the masked envs, a mis-shaped observation refused.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..interfaces import EstimatorOutput, UncertaintyEstimator, estimator_key_of
from ..layout import ACTION_DIM, OBS_DIM
from ..schemas import EstimatorIdentity
from ..uncertainty import ensemble_variance
from ._checks import expect_array, expect_declared, fail


def _observations(n_steps: int, n_envs: int, obs_like: np.ndarray | None) -> np.ndarray:
    """`(n_steps, n_envs, 29)` smooth random observations around `obs_like`."""
    rng = np.random.default_rng(1234)
    base = np.zeros(OBS_DIM) if obs_like is None else np.asarray(obs_like, dtype=np.float64)
    walk = np.cumsum(rng.normal(0.0, 0.01, size=(n_steps, n_envs, OBS_DIM)), axis=0)
    return base + walk


def _run(est: UncertaintyEstimator, obs_seq: np.ndarray) -> list[EstimatorOutput]:
    est.reset(n_envs=obs_seq.shape[1])
    return [est.predict(o) for o in obs_seq]


def _check_output(est: UncertaintyEstimator, out: object, n_envs: int) -> EstimatorOutput:
    if not isinstance(out, EstimatorOutput):
        fail(
            est,
            f"predict() returned {type(out).__name__}",
            "return safechem_core.interfaces.EstimatorOutput",
        )
    assert isinstance(out, EstimatorOutput)
    a = int(est.action_dim)
    m = int(est.n_members)
    expect_array(est, out.action, "action", (n_envs, a), dtype_kind="f", finite=True)
    expect_array(est, out.sigma2, "sigma2", (n_envs, a), dtype_kind="f", finite=True)
    expect_array(
        est, out.member_actions, "member_actions", (m, n_envs, a), dtype_kind="f", finite=True
    )
    if np.any(out.sigma2 < 0):
        fail(est, "sigma2 has negative entries", "a variance is >= 0")
    ref = ensemble_variance(out.member_actions)
    if not np.allclose(out.sigma2, ref, rtol=1e-5, atol=1e-10):
        fail(
            est,
            "sigma2 is not the members' variance (paper Eq. 2)",
            "use safechem_core.uncertainty.ensemble_variance(member_actions)",
        )
    if not np.allclose(out.action, out.member_actions.mean(axis=0), rtol=1e-5, atol=1e-8):
        fail(
            est,
            "action is not the mean of the member actions",
            "return the ensemble mean as the proposed action",
        )
    return out


def _check_declared(est: UncertaintyEstimator) -> None:
    """`n_members`, `action_dim`, `estimator_key`, `identity`: what the Shield and the
    pipeline read (declared on `UncertaintyEstimator`)."""
    if not isinstance(est.n_members, int | np.integer) or est.n_members < 1:
        fail(est, f"n_members is {est.n_members!r}", "set n_members to the ensemble size")
    if est.action_dim != ACTION_DIM:
        fail(
            est,
            f"action_dim is {est.action_dim!r}",
            f"keep the SDK layout: {ACTION_DIM} (7 joint targets + the gripper width)",
        )
    key = estimator_key_of(est)  # the old name `checkpoint_hash` too, with a warning
    if key is not None and not isinstance(key, str):
        fail(
            est,
            f"estimator_key is {key!r} ({type(key).__name__}), not str or None",
            "set estimator_key to the identity key string, or None (unbound)",
        )
    ident = expect_declared(
        est,
        "identity",
        (EstimatorIdentity, type(None)),
        "a safechem_core.schemas.EstimatorIdentity, or None",
    )
    if ident is not None and ident.key() != key:
        fail(
            est,
            f"estimator_key is {key!r} but identity.key() is {ident.key()!r}",
            "set estimator_key = identity.key() (thresholds bind to it)",
        )


def check_estimator(
    make: Callable[[], UncertaintyEstimator],
    *,
    n_envs: int = 3,
    n_steps: int = 6,
    obs_like: np.ndarray | None = None,
) -> None:
    """Run every estimator check on estimators built by `make()`.

    Args:
        make: zero-argument factory returning a fresh estimator.
        n_envs: batch size to test with (>= 2 to check per-env resets).
        n_steps: length of the observation sequences.
        obs_like: a typical `(29,)` observation the inputs are drawn around (default zeros).
    """
    est = make()
    if not isinstance(est, UncertaintyEstimator):
        fail(
            est,
            "is not an UncertaintyEstimator",
            "subclass safechem_core.interfaces.UncertaintyEstimator",
        )
    _check_declared(est)
    seq = _observations(n_steps, n_envs, obs_like)
    first = _run(est, seq)
    for out in first:
        _check_output(est, out, n_envs)

    _check_determinism(est, make, seq, first)
    if n_envs >= 2:
        _check_masked_reset(est, seq, first, n_envs)
    _check_bad_input(est, n_envs)


def _check_determinism(
    est: UncertaintyEstimator,
    make: Callable[[], UncertaintyEstimator],
    seq: np.ndarray,
    first: list[EstimatorOutput],
) -> None:
    """The same inputs after reset give the same outputs, in a fresh instance too."""
    again = _run(est, seq)
    other = _run(make(), seq)
    for a, b, c in zip(first, again, other):
        if not np.array_equal(a.action, b.action):
            fail(
                est,
                "the same observations after reset() gave different actions",
                "clear all recurrent state in reset() and avoid sampling noise",
            )
        if not np.allclose(a.action, c.action, rtol=1e-6, atol=1e-9):
            fail(
                est,
                "two fresh instances gave different actions on the same inputs",
                "seed or load the members deterministically",
            )


def _check_masked_reset(
    est: UncertaintyEstimator, seq: np.ndarray, first: list[EstimatorOutput], n_envs: int
) -> None:
    """Per-env reset: env 0 restarts, the others carry on."""
    est.reset(n_envs=n_envs)
    for o in seq[:-1]:
        est.predict(o)
    mask = np.zeros(n_envs, dtype=bool)
    mask[0] = True
    est.reset(mask=mask)
    out = est.predict(seq[0])
    if not np.allclose(out.action[0], first[0].action[0], rtol=1e-6, atol=1e-9):
        fail(
            est,
            "after reset(mask=[True, ...]) env 0 did not behave like a fresh episode",
            "reset the recurrent state of the masked envs",
        )
    cont = _run(est, seq)[-1]  # reference: an uninterrupted run
    est.reset(n_envs=n_envs)
    for o in seq[:-1]:
        est.predict(o)
    est.reset(mask=mask)
    out = est.predict(seq[-1])
    if not np.allclose(out.action[1:], cont.action[1:], rtol=1e-6, atol=1e-9):
        fail(
            est,
            "reset(mask=[True, False, ...]) changed the envs outside the mask",
            "reset only the masked envs' recurrent state",
        )


def _check_bad_input(est: UncertaintyEstimator, n_envs: int) -> None:
    """Bad input is an error (with a message), not garbage."""
    est.reset(n_envs=n_envs)
    try:
        est.predict(np.zeros((n_envs, OBS_DIM - 1)))
    except Exception as exc:
        if not str(exc):
            fail(
                est,
                "a wrongly shaped observation raised an error with no message",
                "say which shape was expected",
            )
    else:
        fail(
            est,
            "a wrongly shaped observation (n_envs, 28) was accepted",
            "validate obs.shape == (n_envs, 29)",
        )
