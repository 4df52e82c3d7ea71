"""The abstract interfaces every component implements (docs/architecture.md, "Interfaces").

All of them are batched over environments: the leading dimension of every array is `n_envs`.
Arrays are numpy, float64 unless stated. Units: m, rad, s, N, N·m.
"""

from __future__ import annotations

import abc
import inspect
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .errors import ConfigError, RenderUnavailable
from .layout import ACTION_DIM, CONTROL_DT_S, MONITORED_COMPONENTS, OBS_DIM

if TYPE_CHECKING:
    from .schemas import EstimatorIdentity

# --------------------------------------------------------------------------------------------
# records passed between components


@dataclass
class TaskState:
    """The privileged state of `n_envs` environments, for backup controllers and tests.

    Every array has leading dimension `n_envs`. Positions in the robot base frame (m),
    quaternions (w, x, y, z). `extras` holds task-specific arrays (e.g. ``"seated"``), each
    with leading dimension `n_envs`; `layout` holds per-env scene facts the task drew at reset
    (support positions, slot positions), each an `(n_envs, ...)` array.
    """

    joint_pos: np.ndarray  # (n, 7) rad
    joint_vel: np.ndarray  # (n, 7) rad/s
    finger_pos: np.ndarray  # (n, 2) m, each finger 0..0.04
    tcp_pos: np.ndarray  # (n, 3) m
    tcp_quat: np.ndarray  # (n, 4) (w, x, y, z)
    object_pos: np.ndarray  # (n, 3) m
    object_quat: np.ndarray  # (n, 4) (w, x, y, z)
    object_linvel: np.ndarray  # (n, 3) m/s
    object_angvel: np.ndarray  # (n, 3) rad/s
    goal_pos: np.ndarray  # (n, 3) m
    grasped: np.ndarray  # (n,) bool: both fingers touch the object
    finger_contacts: np.ndarray  # (n, 2) bool: left, right finger touches the object
    wrist_force: np.ndarray  # (n, 3) N, in the flange frame
    wrist_torque: np.ndarray  # (n, 3) N·m, in the flange frame
    step: np.ndarray  # (n,) int: control steps since the env's reset
    task: str = ""
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    layout: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_envs(self) -> int:
        return int(self.joint_pos.shape[0])

    def select(self, index: np.ndarray | slice | int) -> TaskState:
        """The same record restricted to some envs (boolean mask, index array or slice)."""
        idx = np.array([index]) if isinstance(index, int) else index
        kwargs: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                kwargs[name] = value[idx]
            elif isinstance(value, dict):
                kwargs[name] = {k: v[idx] for k, v in value.items()}
            else:
                kwargs[name] = value
        return TaskState(**kwargs)


@dataclass(frozen=True)
class EstimatorOutput:
    """What an `UncertaintyEstimator` proposes for one control step.

    Attributes:
        action: `(n_envs, action_dim)` the ensemble mean action (`a_learned`).
        sigma2: `(n_envs, action_dim)` per-component variance across members (paper Eq. 2).
        member_actions: `(M, n_envs, action_dim)` every member's action.
    """

    action: np.ndarray
    sigma2: np.ndarray
    member_actions: np.ndarray


@dataclass(frozen=True)
class SwitchDecision:
    """A `Switcher`'s verdict for one step.

    Attributes:
        flagged: `(n_envs, A)` bool, the paper's D[i, t].
        counts: `(n_envs, A)` int, threshold crossings inside the window.
        switch: `(n_envs,)` bool, hand over to the backup.
        score: `(n_envs,)` float or None, the switcher's detection statistic at this step,
            normalised so that the switch fires (before latching) exactly when
            ``score >= 1.0``; the detector metrics rank episodes by it (e.g. the peak-window
            switcher's min_components-th largest window count / n_peaks). None: the switcher
            exposes no score.
    """

    flagged: np.ndarray
    counts: np.ndarray
    switch: np.ndarray
    score: np.ndarray | None = None


@dataclass(frozen=True)
class BackupOutput:
    """A `BackupController`'s action for one step.

    Attributes:
        action: `(n_envs, action_dim)` joint targets (rad) + gripper width (m).
        phase: per env, the name of the phase it is in (``"hold"`` when it holds).
        unrecoverable: per env, None or the reason it declared the state unrecoverable.
    """

    action: np.ndarray
    phase: list[str]
    unrecoverable: list[str | None]


# --------------------------------------------------------------------------------------------
# interfaces


class TaskEnv(abc.ABC):
    """One simulator running one task for `n_envs` environments (Gymnasium vector conventions).

    Contract:
      * `reset(seed, mask)` -> `(obs, info)`; `obs` is `(n_envs, 29)` float64 in the layout of
        `safechem_core.layout`. With `mask` (bool `(n_envs,)`) only those envs are reset, the
        others keep their state. The same `seed` gives the same episodes, bit for bit.
        Randomness comes from the SDK's seeded generator, never the engine's RNG.
      * `step(action)` with `action` `(n_envs, 8)` (7 joint targets in rad, clipped to the
        limits, + gripper opening width in m, 0 closed .. 0.08 open) -> `(obs, reward,
        terminated, truncated, info)`; `reward`, `terminated`, `truncated` are `(n_envs,)`.
        No auto-reset. `info` carries on every step `"success"` and `"safety_violation"`
        (`(n_envs,)` bool) and `"violation_kind"` (list of None or a kind such as ``"drop"``).
      * `task_state()` -> `TaskState`, the privileged state after the last reset/step.
      * The env owns all simulator state; `close()` frees it.
      * Optional: a simulator with `seeds_per_env = True` also accepts an int array `(n_envs,)`
        as `seed`: env i then draws from ``SeedSequence(seed[i], spawn_key=(0,))``, the episode
        a single env reset with ``seed[i]`` gets, so an episode does not depend on its slot
        (the pipeline uses this to make results independent of `n_envs`).
    """

    simulator: ClassVar[str] = ""
    seeds_per_env: ClassVar[bool] = False
    observation_dim: ClassVar[int] = OBS_DIM
    action_dim: ClassVar[int] = ACTION_DIM
    control_dt_s: ClassVar[float] = CONTROL_DT_S

    n_envs: int
    task: str

    @abc.abstractmethod
    def reset(
        self, seed: int | np.ndarray | None = None, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all envs (or those in `mask`) and return `(obs, info)`."""

    @abc.abstractmethod
    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply `action` for one control step (1 / 50 s)."""

    @abc.abstractmethod
    def task_state(self) -> TaskState:
        """The privileged state of every env."""

    @property
    def action_low(self) -> np.ndarray:
        """`(8,)` lower bounds of the action (joint limits, gripper 0)."""
        raise NotImplementedError

    @property
    def action_high(self) -> np.ndarray:
        """`(8,)` upper bounds of the action (joint limits, gripper 0.08 m)."""
        raise NotImplementedError

    def render(self, env_index: int = 0) -> np.ndarray:
        """An RGB frame `(H, W, 3)` uint8 of one env; raises `RenderUnavailable` without GL."""
        raise RenderUnavailable(f"{type(self).__name__} does not render")

    def close(self) -> None:  # noqa: B027 - optional hook
        """Free simulator resources."""


def renamed_note(owner: Any) -> str:
    """The deprecation message of `owner`'s `checkpoint_hash`, now `estimator_key`."""
    return (
        f"{type(owner).__name__}.checkpoint_hash is deprecated: it is the estimator's "
        "identity key and is now called estimator_key. Fix: set and read estimator_key "
        "(the same value); checkpoint_hash still works for now."
    )


class CheckpointHashAlias:
    """``checkpoint_hash``, the deprecated name of ``estimator_key`` (it was never a bare
    hash): reading or setting it warns and reads or sets ``estimator_key``."""

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        warnings.warn(renamed_note(obj), DeprecationWarning, stacklevel=2)
        return obj.estimator_key

    def __set__(self, obj: Any, value: str | None) -> None:
        warnings.warn(renamed_note(obj), DeprecationWarning, stacklevel=2)
        obj.estimator_key = value


class UncertaintyEstimator(abc.ABC):
    """A learned policy that also says how unsure it is.

    Contract: `predict(obs)` with `obs` `(n_envs, 29)` returns an `EstimatorOutput`; the
    estimator keeps its own recurrent state per env, advanced by each `predict`. `reset(n_envs)`
    clears all state (and sets the batch size); `reset(mask=m)` clears only the envs in `m`.
    Output must be deterministic given the same inputs after the same resets.
    """

    n_members: int
    action_dim: int = ACTION_DIM
    #: the estimator's identity key, which thresholds bind to: ``identity.key()`` (the
    #: checkpoint's content hash followed by the settings that change sigma2, e.g.
    #: ``+members=3``) or a stand-in of the same form; None: unbound. Read it through
    #: `estimator_key_of`, which also reads the old name `checkpoint_hash`
    estimator_key: str | None = None
    #: the structured identity thresholds bind to (content hash, members, precision, ...;
    #: `estimator_key` is its key), None where the estimator has none
    identity: EstimatorIdentity | None = None
    #: deprecated: the old name of `estimator_key`; an estimator written before the rename
    #: that sets it still binds (with a `DeprecationWarning`)
    checkpoint_hash = CheckpointHashAlias()

    @abc.abstractmethod
    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Clear recurrent state of all envs, or of those in `mask`."""

    @abc.abstractmethod
    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        """One control step for every env."""


def estimator_key_of(estimator: Any) -> str | None:
    """The key thresholds bind to: `estimator.estimator_key`, or, for an estimator written
    before the rename, its `checkpoint_hash` (with a `DeprecationWarning` naming the fix).

    The one place the key is read (the Shield, the pipeline, the conformance kit), so that
    third-party estimators that set only the old name keep binding their thresholds.
    """
    key: str | None = getattr(estimator, "estimator_key", None)
    if key is not None:
        return key
    # the base class's `checkpoint_hash` is the alias of `estimator_key` (None here); only a
    # subclass's own class attribute or property, or a duck-typed estimator's, is a legacy key
    legacy = inspect.getattr_static(estimator, "checkpoint_hash", None)
    if legacy is None or isinstance(legacy, CheckpointHashAlias):
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # one warning, this one
        value: str | None = getattr(estimator, "checkpoint_hash", None)
    if value is not None:
        warnings.warn(renamed_note(estimator), DeprecationWarning, stacklevel=2)
    return value


def renamed_key_argument(
    estimator_key: str | None, checkpoint_hash: str | None, where: str
) -> str | None:
    """`estimator_key`, or the deprecated keyword `checkpoint_hash` of `where` (warned about);
    both given and different is an error."""
    if checkpoint_hash is None:
        return estimator_key
    warnings.warn(
        f"{where}(checkpoint_hash=...) is deprecated: the argument is the estimator's identity "
        "key and is now called estimator_key. Fix: pass estimator_key= (or the key as the "
        "third positional argument).",
        DeprecationWarning,
        stacklevel=3,
    )
    if estimator_key is not None and estimator_key != checkpoint_hash:
        raise ConfigError(
            f"{where}: estimator_key {estimator_key!r} and checkpoint_hash {checkpoint_hash!r} "
            "disagree. Fix: pass estimator_key only (checkpoint_hash is its old name)."
        )
    return checkpoint_hash


class ThresholdCalibrator(abc.ABC):
    """Turns per-component variances of successful rollouts into thresholds.

    Contract: ``calibrate(samples, quantiles, estimator_key, components=comps, episodes=eps)``, the
    key always the third positional argument (so calibrators written before it was renamed from
    ``checkpoint_hash`` keep working), where `samples` is an `(N, A)` array or a list of A
    one-dimensional arrays (ragged) of the successful steps' variances, `components` names the
    action component of each of the A columns and `episodes` is a list of `(T_e, A)` sigma2 arrays,
    one per successful episode (None when the caller has no episode structure). It returns a
    `Thresholds` record with `theta` of shape `(len(quantiles), A)`, non-decreasing in the quantile.
    A calibrator whose method needs whole episodes (e.g. split-conformal) declares
    ``needs_episodes = True`` and raises `CalibrationError` when `episodes` is None.
    """

    #: True: `calibrate` needs `episodes` (per-episode structure), not only pooled `samples`
    needs_episodes: ClassVar[bool] = False

    @abc.abstractmethod
    def calibrate(
        self,
        samples: Any,
        quantiles: tuple[float, ...] = (0.90, 0.95, 0.99),
        estimator_key: str | None = None,
        *,
        components: Sequence[int] | None = None,
        episodes: Sequence[np.ndarray] | None = None,
    ) -> Any:
        """Return a `safechem_core.schemas.Thresholds` record."""


class Switcher(abc.ABC):
    """Consumes `sigma2` step by step and says, per env, when to hand over to the backup.

    Contract: a pure state machine with no simulator knowledge. `reset(n_envs)` starts every
    env afresh; `reset(mask=m)` restarts only the envs in `m` (their history is forgotten);
    `update(sigma2 (n_envs, A), theta (A,))` -> `SwitchDecision`. A switcher that also reads
    the observation (e.g. task progress) sets `needs_obs` True and has
    ``update(sigma2, theta, obs=None)`` with `obs` the `(n_envs, 29)` observation of the step;
    hosts call `decide`, which passes `obs` only to such switchers. When the decision carries
    a `score`, ``score >= 1`` is exactly the step's (un-latched) vote.
    """

    #: True: `update` takes the step's observation as ``obs=`` (an instance attribute, so
    #: that a combining switcher can say whether any of its children needs it)
    needs_obs: bool = False
    #: config fields the pipeline's calibration grid may search for this switcher (e.g.
    #: peak-window: ``("window", "n_peaks")``); empty: it runs with its config as given
    grid_settings: ClassVar[tuple[str, ...]] = ()
    #: True: once an env's switch fires it stays on the backup until that env's reset (the
    #: paper's rule); False: the shield may hand control back when the switcher says so
    #: (never after a fault). An instance attribute where a config sets it.
    latch: bool = True

    def decide(
        self, sigma2: np.ndarray, theta: np.ndarray, obs: np.ndarray | None = None
    ) -> SwitchDecision:
        """`update` as a host calls it: with ``obs=obs`` only when `needs_obs` is True."""
        if self.needs_obs:
            update: Any = self.update  # the subclass's signature has `obs`
            decision: SwitchDecision = update(sigma2, theta, obs=obs)
            return decision
        return self.update(sigma2, theta)

    @abc.abstractmethod
    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Forget the history of all envs, or of those in `mask`."""

    @abc.abstractmethod
    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
        """Advance one step."""


class BackupController(abc.ABC):
    """A deterministic controller that finishes the task safely from any state.

    Contract: `act(state, obs, mask)` returns a `BackupOutput` for all `n_envs` rows; rows
    outside `mask` (bool `(n_envs,)`, default all) may hold. The controller infers its phase
    from the state, so it can take over mid-task: `reset(mask=m)` makes the envs in `m`
    re-infer their phase at the next `act`. It reports its phase every step.
    """

    #: the robot it commands (``"fp3"``, ``"toy"`` or a robot description TOML path): the
    #: Shield's envelope enforces that robot's limits unless its config names another
    robot: str = "fp3"

    @abc.abstractmethod
    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Forget the phase of all envs, or of those in `mask`."""

    @abc.abstractmethod
    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        """A safe action for every env."""


__all__ = [
    "MONITORED_COMPONENTS",
    "BackupController",
    "BackupOutput",
    "EstimatorOutput",
    "SwitchDecision",
    "Switcher",
    "TaskEnv",
    "TaskState",
    "ThresholdCalibrator",
    "UncertaintyEstimator",
]
