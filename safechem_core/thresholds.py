"""The thresholds record and what it is bound to (exported to spec/schemas/).

`Thresholds` holds theta[q][i], the calibrated threshold of monitored component i for
quantile q, with the calibrator's false-alarm statement (`FalseAlarmBound`) where it makes
one, and the `EstimatorIdentity` of the estimator whose variances it was calibrated on: the
Shield refuses thresholds bound to another estimator. spec/CALIBRATION.md is the contract.
Re-exported by `safechem_core.schemas`, so ``from safechem_core.schemas import Thresholds``
keeps working.
"""

from __future__ import annotations

import itertools
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field, PrivateAttr, field_validator, model_validator

from .errors import CheckpointError, ConfigError
from .interfaces import renamed_note
from .schema_base import RenamedField, StrictModel, load_model


class FalseAlarmBound(StrictModel):
    """The finite-sample false-alarm statement a calibrator's thresholds support.

    For a fresh nominal (successful) episode exchangeable with the calibration episodes, the
    probability that a peak-window switcher with ``n_peaks >= 1``, ``min_components`` equal to
    the one here, ``window <= window`` (any window when None) and ``burn_in >=`` the one here
    fires anywhere in the episode, at the thresholds of quantile q, is at most ``alpha[q]``
    (split conformal prediction; `safechem_core.calibration.conformal`).
    """

    alpha: list[float] = Field(description="per quantile q: the bound alpha = 1 - q")
    min_components: int = Field(ge=1, description="the switcher's min_components it holds for")
    window: int | None = Field(
        ge=0, description="it holds for windows up to this (steps); None: for any window"
    )
    burn_in: int = Field(ge=0, description="it holds for switchers with at least this burn_in")
    n_fit_episodes: int = Field(ge=1, description="episodes that set the per-component scales")
    n_conformal_episodes: int = Field(
        ge=1, description="episodes whose scores set tau (n in the bound)"
    )
    tau: list[float] = Field(description="per quantile: the conformal quantile of the scores")
    scales: list[float] = Field(description="per component: the scale s_i; theta = tau * s_i")
    statement: str = Field(description="the statement in words")


_log = logging.getLogger("safechem.thresholds")

#: what `Thresholds.estimator_key` was called before (files on disk still have it)
_OLD_KEY = "checkpoint_hash"

#: no sigma2 of actions inside the envelope can reach this (rad^2: a 60 rad spread between
#: members); a theta above it only ever disables the shield, so it is refused
THETA_MAX = 1e3
#: theta more than this factor above the largest (or below the smallest) positive calibration
#: sample was not made from those samples (a hand edit, a unit slip)
THETA_RANGE_FACTOR = 1e3


class EstimatorIdentity(StrictModel):
    """What thresholds are bound to: the estimator exactly as it produced the variances.

    Each field changes sigma2, so thresholds calibrated for one identity are meaningless for
    another; `Thresholds.check_checkpoint` names the fields that differ. `key()` is the string
    form, ``estimator_key`` (content hash plus suffixes), which files written before the
    identity existed stored alone (as ``checkpoint_hash``, its old name), so those files still
    bind.
    """

    content_hash: str = Field(min_length=1, description="the checkpoint file's content hash")
    members: int = Field(ge=1, description="members used (the first k)")
    n_members_total: int = Field(ge=1, description="members the checkpoint holds")
    precision: str = Field("float32", description="inference precision of the weights")
    action_mode: str = Field("best_mode", description="how a member's action is read")
    hidden_reset: int | None = Field(
        description="steps between recurrent-state resets (None: never)"
    )
    seq_length: int | None = Field(
        None, description="the training sequence length (the default hidden_reset)"
    )
    features: str | None = Field(None, description="the observation features the members read")
    chunk_decay: float | None = Field(
        None, description="temporal ensembling of action chunks (None: one action per step)"
    )
    gripper_vote_m: float | None = Field(
        None, description="the gripper read as the members' vote at this width (None: mean)"
    )

    @model_validator(mode="after")
    def _members_fit(self) -> EstimatorIdentity:
        if self.members > self.n_members_total:
            raise ValueError(
                f"members={self.members} exceeds n_members_total={self.n_members_total}"
            )
        return self

    def key(self) -> str:
        """The ``estimator_key`` string: content hash + ``+members=k`` etc."""
        suffix = "" if self.members == self.n_members_total else f"+members={self.members}"
        suffix += "+mixture_mean" if self.action_mode == "mixture_mean" else ""
        suffix += "" if self.precision == "float32" else f"+{self.precision}"
        if self.hidden_reset != self.seq_length:
            suffix += f"+hidden_reset={self.hidden_reset or 'never'}"
        if self.chunk_decay is not None:
            suffix += f"+chunk_decay={self.chunk_decay:g}"
        if self.gripper_vote_m is not None:
            suffix += f"+gripper_vote={self.gripper_vote_m:g}"
        return self.content_hash + suffix

    def differences(self, other: EstimatorIdentity) -> list[str]:
        """``"field: mine vs other"`` for every field that differs."""
        return [
            f"{name}: {getattr(self, name)!r} vs {getattr(other, name)!r}"
            for name in type(self).model_fields
            if getattr(self, name) != getattr(other, name)
        ]


class EstimatorKeyed(RenamedField):
    """Base of the records that carry an `estimator_key` field, called ``checkpoint_hash``
    before the rename (`Thresholds`, the pipeline's `CalibrationReport`): files written under
    the old name load and bind, without a warning (they are data: rewriting one in a run
    directory would change the sha256 its cells are keyed by), the published schema lists it
    as deprecated, and `.checkpoint_hash` reads `estimator_key` with a `DeprecationWarning`.
    Subclasses declare the field."""

    RENAMED = (_OLD_KEY, "estimator_key")
    if TYPE_CHECKING:  # declared by each subclass (as a field there: its place in the schema)
        estimator_key: str | None

    def _renamed_note(self) -> str:
        return renamed_note(self)

    @property
    def checkpoint_hash(self) -> str | None:
        """Deprecated: the old name of `estimator_key`."""
        return self._old_name()


class Thresholds(EstimatorKeyed):
    """Calibrated thresholds theta[q, i] for the monitored action components.

    Bound to the estimator it was calibrated on (`estimator`, the structured identity, and
    `estimator_key`, its string key; files and code written before the rename say
    ``checkpoint_hash``, read as `estimator_key`); the Shield refuses a mismatch, and a bound
    estimator refuses unbound thresholds unless `allow_unbound` was called (logged). `calibrator`
    names the calibrator that made it; `bandwidths` is the KDE's (None for a calibrator without
    one); `false_alarm`, where present, is the finite-sample statement the thresholds support;
    `sample_range`, where present, is the range of the positive calibration samples, and a theta
    orders of magnitude outside it is refused.
    """

    schema_version: Literal[1] = 1
    quantiles: list[float] = Field(min_length=1, description="q values, increasing, in (0, 1)")
    components: list[int] = Field(
        min_length=1, description="indices of the monitored action components"
    )
    theta: list[list[float]] = Field(description="theta[q][i]: one row per quantile")
    bandwidths: list[float] | None = Field(
        None, description="KDE bandwidth per component (variance units); None: not a KDE"
    )
    n_samples: list[int] = Field(
        description="samples used per component (kde: the non-zero sigma2; conformal: the "
        "positive sigma2 of the fitting episodes, which set the scales)"
    )
    calibrator: str = Field("kde", description="the registered calibrator that made the record")
    method: str = Field(
        "exact", description="how the quantiles were computed (kde: 'exact' or 'binned')"
    )
    estimator_key: str | None = Field(
        None,
        description="the estimator's identity key (EstimatorIdentity.key(): the checkpoint's "
        "content hash followed by settings suffixes such as +members=3); None: unbound. "
        "Older files call it checkpoint_hash",
    )
    window: int | None = Field(None, ge=0, description="calibrated window w, if a grid was run")
    n_peaks: int | None = Field(None, ge=1, description="calibrated n_peaks, if a grid was run")
    false_alarm: FalseAlarmBound | None = Field(
        None, description="the false-alarm statement the thresholds support, if any"
    )
    estimator: EstimatorIdentity | None = Field(
        None, description="the structured identity of the estimator (None: older files)"
    )
    sample_range: list[list[float]] | None = Field(
        None,
        description="per component [min, max] of the positive calibration samples (None: "
        "not recorded); theta must lie within a factor THETA_RANGE_FACTOR of it",
    )
    _unbound_reason: str | None = PrivateAttr(None)

    @field_validator("quantiles")
    @classmethod
    def _quantiles_valid(cls, v: list[float]) -> list[float]:
        for q in v:
            if not 0.0 < q < 1.0:
                raise ValueError(f"quantile {q} is outside (0, 1)")
        if any(b <= a for a, b in itertools.pairwise(v)):
            raise ValueError(f"quantiles {v} must be strictly increasing")
        return v

    @model_validator(mode="after")
    def _shapes_agree(self) -> Thresholds:
        n_q, n_a = len(self.quantiles), len(self.components)
        if len(self.theta) != n_q or any(len(row) != n_a for row in self.theta):
            raise ValueError(
                f"theta must be {n_q} rows (one per quantile) of {n_a} values (one per "
                f"component); got {[len(r) for r in self.theta]}"
            )
        for name in ("bandwidths", "n_samples"):
            value = getattr(self, name)
            if value is not None and len(value) != n_a:
                raise ValueError(f"{name} must have {n_a} entries (one per component)")
        fa = self.false_alarm
        if fa is not None:
            if len(fa.alpha) != n_q or len(fa.tau) != n_q:
                raise ValueError(f"false_alarm.alpha and .tau must have {n_q} entries (quantiles)")
            if len(fa.scales) != n_a:
                raise ValueError(f"false_alarm.scales must have {n_a} entries (one per component)")
        for row in self.theta:
            if not all(np.isfinite(row)) or any(t < 0 for t in row):
                raise ValueError(f"theta values must be finite and >= 0; got {row}")
        self._check_theta_range()
        if self.estimator is not None:
            key = self.estimator.key()
            if self.estimator_key is None:
                self.__dict__["estimator_key"] = key  # no re-validation loop
            elif self.estimator_key != key:
                raise ValueError(
                    f"estimator_key {self.estimator_key!r} disagrees with the estimator "
                    f"identity (key {key!r}). Fix: drop estimator_key or recalibrate."
                )
        return self

    def _check_theta_range(self) -> None:
        """Refuse theta that cannot have come from the calibration samples (why: theta = 1e300
        is a valid float and silently disables the shield)."""
        ranges = self.sample_range
        if ranges is not None and len(ranges) != len(self.components):
            raise ValueError(
                f"sample_range must have {len(self.components)} [min, max] pairs (one per "
                f"component); got {len(ranges)}"
            )
        for r, q in enumerate(self.quantiles):
            for i, comp in enumerate(self.components):
                t = self.theta[r][i]
                where = f"theta[{r}][{i}] (q={q}, component {comp}) = {t:g}"
                if t > THETA_MAX:
                    raise ValueError(
                        f"{where} is above {THETA_MAX:g}, a variance no action inside the "
                        "envelope can reach: the shield would never switch. Fix: recalibrate "
                        "(safechem-shield calibrate) instead of editing theta."
                    )
                if ranges is None:
                    continue
                lo, hi = ranges[i]
                if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo <= hi):
                    raise ValueError(f"sample_range[{i}] = {ranges[i]} must be 0 <= min <= max")
                if t > hi * THETA_RANGE_FACTOR or (lo > 0 and t < lo / THETA_RANGE_FACTOR):
                    raise ValueError(
                        f"{where} lies orders of magnitude outside its calibration samples "
                        f"[{lo:g}, {hi:g}] (allowed: a factor {THETA_RANGE_FACTOR:g}). Fix: "
                        "recalibrate on rollouts of this estimator instead of editing theta."
                    )

    def theta_for(self, q: float) -> np.ndarray:
        """`(A,)` thresholds for quantile `q` (which must be one of `quantiles`)."""
        for i, qq in enumerate(self.quantiles):
            if abs(qq - q) < 1e-12:
                return np.asarray(self.theta[i], dtype=np.float64)
        raise ConfigError(
            f"quantile q={q} was not calibrated; this thresholds record has {self.quantiles}. "
            "Fix: pick one of those or recalibrate with it."
        )

    @property
    def bound(self) -> bool:
        """Whether the record names the estimator it was calibrated for."""
        return self.estimator_key is not None

    def allow_unbound(self, reason: str) -> Thresholds:
        """A copy that a bound estimator accepts although it names no estimator.

        The explicit override for thresholds calibrated outside the pipeline; every use is
        logged (logger ``safechem.thresholds``, WARNING) with `reason`.
        """
        if not reason or not reason.strip():
            raise ConfigError(
                "allow_unbound(reason=''): say why these unbound thresholds fit the estimator "
                "(it is logged). Fix: pass a reason, or recalibrate on its rollouts."
            )
        out = self.model_copy()
        out._unbound_reason = reason.strip()
        return out

    def check_checkpoint(
        self,
        estimator: str | EstimatorIdentity | None,
        *,
        allow_unbound: str | None = None,
    ) -> None:
        """Raise `CheckpointError` unless these thresholds belong to `estimator`.

        Args:
            estimator: the estimator's `EstimatorIdentity`, or its string key
                (``estimator_key``), or None for an estimator that names no checkpoint.
            allow_unbound: a reason to accept unbound thresholds (logged); the same as
                `allow_unbound()` on the record.
        """
        if isinstance(estimator, EstimatorIdentity):
            ident: EstimatorIdentity | None = estimator
            key: str | None = estimator.key()
        else:
            ident, key = None, estimator or None
        if key is None:
            return  # an estimator without identity (toy doubles, a user's own policy)
        if not self.bound:
            reason = allow_unbound or self._unbound_reason
            if reason:
                _log.warning(
                    "unbound thresholds accepted for estimator %s (override: %s)", key, reason
                )
                return
            raise CheckpointError(
                f"these thresholds name no estimator (estimator_key: null) but the estimator "
                f"is {key[:24]}...; they may come from another ensemble, which would make the "
                "shield meaningless. Fix: recalibrate on rollouts of this estimator "
                "(safechem-shield calibrate ROLLOUTS.hdf5 records it), pass "
                "--estimator-key to calibrate, or accept them explicitly with "
                "Thresholds.allow_unbound(reason) (logged)."
            )
        if ident is not None and self.estimator is not None:
            diff = self.estimator.differences(ident)
            if diff:
                raise CheckpointError(
                    "thresholds were calibrated for another estimator ("
                    + "; ".join(f"{d} (thresholds vs estimator)" for d in diff)
                    + "); its variances differ, so theta would be meaningless. Fix: "
                    "recalibrate on rollouts of this estimator or load it as calibrated."
                )
            return
        if self.estimator_key != key:
            mine = self.estimator_key or ""
            raise CheckpointError(
                f"thresholds were calibrated for checkpoint {mine} but this estimator is "
                f"{key} (the suffixes name members, action mode, precision, hidden reset); "
                "thresholds from another ensemble would be meaningless. Fix: recalibrate on "
                "rollouts of this checkpoint (safechem-shield calibrate)."
            )

    @classmethod
    def load(cls, path: str | Path) -> Thresholds:
        """Read and validate a thresholds JSON file."""
        return load_model(cls, path)

    def save(self, path: str | Path) -> None:
        """Write atomically as JSON."""
        from .atomic import write_json

        write_json(path, self.model_dump(mode="json"))
