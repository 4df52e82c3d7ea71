"""The Shield: estimator -> switcher -> backup -> envelope, per step, fail-safe.

Per env, the ensemble's mean action acts until the switcher fires; from then on the backup
acts (the switch latches for the episode unless the switcher is configured otherwise). Anything
that goes wrong on the learned path (the estimator raises, hangs past its budget, returns NaN /
inf, complex or non-numeric arrays or the wrong shape, the observation itself is bad, or its
command leaves the envelope) sends the affected envs to the backup and is recorded. The backup
runs under its own watchdog; its commands are clamped into the envelope. If it fails (raises,
hangs, returns malformed or non-finite output) the affected envs hold: the envelope's safe
state (`safechem_core.envelope`, spec/ENVELOPE.md). Implausible joint readings hold the env
for that step. `step` never raises: whatever a component does, the answer is the backup or the
hold, with the reason in `ShieldInfo` and in the log.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .envelope import Envelope, Measurement, real_array, resolve_limits
from .errors import ConfigError
from .interfaces import (
    BackupController,
    Switcher,
    TaskState,
    UncertaintyEstimator,
    estimator_key_of,
)
from .layout import ACTION_DIM, OBS_DIM
from .schemas import ShieldConfig, Thresholds
from .shield_guard import Guard, check_backup, check_decision, check_estimator

log = logging.getLogger("safechem.shield")

#: how `ShieldInfo.fault` begins when the envelope rejected a learned command; the envelope's
#: reason follows in parentheses ("velocity limit: joint 2 target ... outside [...]")
ENVELOPE_FAULT = "envelope: learned command outside the envelope"

LEARNED, BACKUP, HOLD = "learned", "backup", "hold"


@dataclass
class ShieldInfo:
    """What happened at one Shield step, per env.

    Attributes:
        source: per env, ``"learned"``, ``"backup"`` or ``"hold"`` (who produced the action).
        switched: `(n,)` bool, the env is under backup (or hold) control.
        switch_step: `(n,)` int, the step (counted from the env's reset, first step = 0) at which
            it left the learned policy, -1 if it has not.
        sigma2: `(n, A)` variance of the monitored components (NaN where unavailable).
        flagged: `(n, A)` bool components the switcher flags (the paper's D[i, t]).
        counts: `(n, A)` int threshold crossings in the window.
        phase: per env, the backup's phase name, or None under learned control.
        fault: per env, None or a description of the fault that handed over this episode.
        unrecoverable: per env, None or the backup's reason it cannot recover.
        step: `(n,)` int, this step's index since each env's reset.
        estimator_time_s: wall time of this step's estimator call (0 if skipped).
        member_actions: `(M, n, 8)` the estimator's member actions, when it ran.
        envelope: per env, what the envelope did this step: None (the command passed), or
            ``"learned rejected: <limit>"``, ``"backup clamped: <limit>"``, ``"hold: <why>"``
            (several joined by ``"; "`` in that order).
        hold_reason: per env, why it holds this step (None when it does not).
        command_valid: `(n,)` bool; False where no safe reference existed (no plausible
            reading and no earlier command): the action is the home pose and must not be sent
            to a robot (`BridgeSender.send_shield` refuses it).
        backup_time_s: wall time of this step's backup call (0 if skipped).
    """

    source: list[str]
    switched: np.ndarray
    switch_step: np.ndarray
    sigma2: np.ndarray
    flagged: np.ndarray
    counts: np.ndarray
    phase: list[str | None]
    fault: list[str | None]
    unrecoverable: list[str | None]
    step: np.ndarray
    estimator_time_s: float = 0.0
    member_actions: np.ndarray | None = field(default=None, repr=False)
    envelope: list[str | None] = field(default_factory=list)
    hold_reason: list[str | None] = field(default_factory=list)
    command_valid: np.ndarray = field(default_factory=lambda: np.ones(0, dtype=bool))
    backup_time_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict view (e.g. to merge into an env's `info`)."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


class Shield:
    """Composes an estimator, a switcher and a backup into one fail-safe controller.

    Args:
        estimator: the learned policy with its uncertainty (`UncertaintyEstimator`).
        switcher: decides when to hand over (`Switcher`), e.g. ``create("switcher",
            "peak-window")``.
        backup: finishes the task (`BackupController`); its declared `robot` picks the
            envelope's limits unless ``config.envelope.robot`` names one.
        thresholds: calibrated `Thresholds`; None (or ``config.disabled``) never switches on
            uncertainty (the ensemble-alone baseline) but still hands over on faults.
        config: `ShieldConfig` (quantile, monitored components, time budgets, envelope);
            keyword overrides (``quantile=0.99``) are applied on top.

    Raises:
        CheckpointError: the thresholds were calibrated for another checkpoint.
        ConfigError: the quantile, components or envelope do not fit.
    """

    def __init__(
        self,
        estimator: UncertaintyEstimator,
        switcher: Switcher,
        backup: BackupController,
        thresholds: Thresholds | None = None,
        config: ShieldConfig | None = None,
        **overrides: Any,
    ) -> None:
        base = (config or ShieldConfig()).model_dump()
        base.update(overrides)
        from .schemas import validate_model

        self.config: ShieldConfig = validate_model(ShieldConfig, base, source="Shield config")
        self.estimator, self.switcher, self.backup = estimator, switcher, backup
        self.thresholds = thresholds
        action_dim = int(getattr(estimator, "action_dim", ACTION_DIM))
        if thresholds is not None:
            thresholds.check_checkpoint(
                estimator.identity or estimator_key_of(estimator),
                allow_unbound=self.config.allow_unbound_thresholds,
            )
            components = self.config.components or thresholds.components
            if list(components) != list(thresholds.components):
                raise ConfigError(
                    f"Shield components {components} differ from the thresholds' components "
                    f"{thresholds.components}; theta is per component. Fix: leave `components` "
                    "unset or recalibrate for these components."
                )
            self.theta: np.ndarray | None = thresholds.theta_for(self.config.quantile)
        else:
            components = self.config.components or list(range(min(7, action_dim)))
            self.theta = None
        bad = [c for c in components if not 0 <= c < action_dim]
        if bad:
            raise ConfigError(
                f"monitored components {bad} are outside the estimator's {action_dim} action "
                f"components. Fix: use indices in 0..{action_dim - 1}."
            )
        self.components = np.asarray(components, dtype=np.int64)
        declared = backup.robot if isinstance(backup.robot, str) else "fp3"
        self.limits = resolve_limits(self.config.envelope, declared)
        self.envelope = Envelope(self.limits)
        self._guard_calls = Guard()
        self.n_envs = 0
        self.reset(1)

    # ------------------------------------------------------------------ lifecycle

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Start new episodes: all envs (optionally changing `n_envs`) or those in `mask`."""
        if n_envs is not None:
            if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
                raise ConfigError(f"n_envs={n_envs!r} must be an integer >= 1")
            n_envs = int(n_envs)
            self.n_envs = n_envs
            a = len(self.components)
            self._switched = np.zeros(n_envs, dtype=bool)
            self._hold = np.zeros(n_envs, dtype=bool)
            self._switch_step = np.full(n_envs, -1, dtype=np.int64)
            self._step = np.zeros(n_envs, dtype=np.int64)
            self._fault: list[str | None] = [None] * n_envs
            self._unrecoverable: list[str | None] = [None] * n_envs
            self._last_flagged = np.zeros((n_envs, a), dtype=bool)
            self._last_counts = np.zeros((n_envs, a), dtype=np.int64)
            self._clamp_logged = np.zeros(n_envs, dtype=bool)
            self._first_call = {"estimator": True, "backup": True}
            self.envelope.reset(n_envs)
            self._guard("estimator.reset", lambda: self.estimator.reset(n_envs=n_envs))
            self._guard("switcher.reset", lambda: self.switcher.reset(n_envs=n_envs))
            self._guard("backup.reset", lambda: self.backup.reset(n_envs=n_envs))
            return
        m = np.ones(self.n_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if m.shape != (self.n_envs,):
            raise ConfigError(f"reset mask has shape {m.shape}, expected ({self.n_envs},)")
        self._switched[m] = False
        self._hold[m] = False
        self._switch_step[m] = -1
        self._step[m] = 0
        for i in np.flatnonzero(m):
            self._fault[i] = None
            self._unrecoverable[i] = None
        self._last_flagged[m] = False
        self._last_counts[m] = 0
        self._clamp_logged[m] = False
        self.envelope.reset(mask=m)
        self._guard("estimator.reset", lambda: self.estimator.reset(mask=m))
        self._guard("switcher.reset", lambda: self.switcher.reset(mask=m))
        self._guard("backup.reset", lambda: self.backup.reset(mask=m))

    def close(self) -> None:
        """Stop the watchdog thread, if one was started."""
        self._guard_calls.close()

    def _guard(self, what: str, fn: Any) -> None:
        try:
            fn()
        except Exception as exc:  # a failing reset poisons that component for the episode
            log.error("%s raised %s: %s", what, type(exc).__name__, exc)
            reason = f"{what} raised {type(exc).__name__}: {exc}"
            if what.startswith("backup"):
                self._hold[:] = True
            for i in range(self.n_envs):
                self._fault[i] = self._fault[i] or reason
            self._switched[:] = True

    # ------------------------------------------------------------------ the step

    def step(self, obs: np.ndarray, state: TaskState) -> tuple[np.ndarray, ShieldInfo]:
        """One control step for every env: `(action (n_envs, 8), ShieldInfo)`; never raises.

        When the observation's batch size differs from `reset(n_envs)`'s, every row of the
        observation holds (nothing is known about those envs) and the reason is recorded.
        """
        try:
            n_obs = _rows(obs, state)
            if n_obs is not None and n_obs != self.n_envs:
                return self._foreign_step(obs, state, n_obs)
            return self._step_all(obs, state)
        except Exception as exc:  # a bug of the shield itself must not reach the robot either
            log.exception("shield step failed; holding every env")
            return self._emergency(f"shield internal error {type(exc).__name__}: {exc}")

    def _step_all(self, obs: Any, state: TaskState) -> tuple[np.ndarray, ShieldInfo]:
        n = self.n_envs
        obs_arr, obs_problem = real_array(obs, "observation", (n, OBS_DIM))
        meas = self.envelope.measure(obs_arr if not obs_problem else None, state, n)
        if obs_problem:
            self._fault_envs(np.ones(n, bool), obs_problem)
            obs_arr = np.full((n, OBS_DIM), np.nan)
        else:
            bad = ~np.all(np.isfinite(obs_arr), axis=1)
            self._fault_envs(bad, "observation contains NaN or inf")
        sensor_hold = ~meas.ok
        for i in np.flatnonzero(sensor_hold):
            self._fault_one(int(i), f"sensor: {meas.reason[i]}")
        self._enter_backup(sensor_hold)
        notes: list[str | None] = [None] * n

        sigma2_mon, learned, members, est_time = self._learned(obs_arr, obs_problem, meas, notes)
        self._switch(sigma2_mon, obs_arr)
        action = learned.copy()
        phase: list[str | None] = [None] * n
        b_time = self._backup(state, obs_arr, meas, action, phase, notes, ~sensor_hold)

        holding = self._hold | sensor_hold
        hold_reason: list[str | None] = [None] * n
        for i in np.flatnonzero(holding):
            hold_reason[i] = (
                f"sensor: {meas.reason[i]}" if sensor_hold[i] else self._fault[i] or "hold"
            )
        action, valid = self._finish(action, meas, holding, hold_reason, notes, phase)
        source = [HOLD if h else BACKUP if s else LEARNED for h, s in zip(holding, self._switched)]
        info = ShieldInfo(
            source=source,
            switched=self._switched.copy(),
            switch_step=self._switch_step.copy(),
            sigma2=sigma2_mon,
            flagged=self._last_flagged.copy(),
            counts=self._last_counts.copy(),
            phase=phase,
            fault=list(self._fault),
            unrecoverable=list(self._unrecoverable),
            step=self._step.copy(),
            estimator_time_s=est_time,
            member_actions=members,
            envelope=notes,
            hold_reason=hold_reason,
            command_valid=valid,
            backup_time_s=b_time,
        )
        self._step += 1
        return action, info

    def _learned(
        self, obs: np.ndarray, obs_problem: str, meas: Measurement, notes: list[str | None]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, float]:
        """Run the estimator and judge its command: `(sigma2_mon, action, members, time)`."""
        n, a_mon = self.n_envs, len(self.components)
        sigma2_mon = np.full((n, a_mon), np.nan)
        action = np.full((n, ACTION_DIM), np.nan)
        if obs_problem or (self._switched.all() and self._latches()):
            return sigma2_mon, action, None, 0.0
        safe_obs = np.nan_to_num(obs)
        call = self._call(
            "estimator", lambda: self.estimator.predict(safe_obs), self.config.step_budget_s
        )
        if call.problem is not None:
            self._fault_envs(np.ones(n, bool), call.problem)
            return sigma2_mon, action, None, call.elapsed_s
        res, problem = check_estimator(call.out, n, self.components)
        if res is None:
            self._fault_envs(np.ones(n, bool), str(problem))
            return sigma2_mon, action, None, call.elapsed_s
        self._fault_envs(res.rows_bad, "estimator returned NaN or inf")
        judged = ~self._switched & ~res.rows_bad
        for i in self._saturate_gripper(res.action, judged):
            notes[i] = "learned gripper saturated to 0..0.08 m"
        for i, why in enumerate(self.envelope.check(res.action, meas, judged)):
            if why is not None:
                notes[i] = f"learned rejected: {why}"
                self._fault_one(i, f"{ENVELOPE_FAULT} ({why})")
                self._enter_backup(np.arange(n) == i)
        return res.sigma2_mon, res.action, res.member_actions, call.elapsed_s

    def _switch(self, sigma2_mon: np.ndarray, obs: np.ndarray) -> None:
        n = self.n_envs
        if self.theta is None or self.config.disabled or (self._switched.all() and self._latches()):
            return
        try:
            # only a switcher that declares needs_obs is given the observation
            decision = self.switcher.decide(sigma2_mon, self.theta, obs=obs)
        except Exception as exc:
            self._fault_envs(np.ones(n, bool), f"switcher raised {type(exc).__name__}: {exc}")
            return
        parts, problem = check_decision(decision, n, len(self.components))
        if parts is None:
            self._fault_envs(np.ones(n, bool), str(problem))
            return
        self._last_flagged, self._last_counts, switch = parts
        self._enter_backup(switch & ~self._switched)
        if not self._latches():
            # a non-latching switcher may hand control back, except after a fault
            back = self._switched & ~switch & ~self._faulted()
            self._switched[back] = False

    def _backup(
        self,
        state: TaskState,
        obs: np.ndarray,
        meas: Measurement,
        action: np.ndarray,
        phase: list[str | None],
        notes: list[str | None],
        usable: np.ndarray,
    ) -> float:
        """Run the backup for the switched envs and write its clamped commands into `action`."""
        use = self._switched & ~self._hold & usable
        if not use.any():
            return 0.0
        call = self._call(
            "backup", lambda: self.backup.act(state, obs, use.copy()), self.config.backup_budget_s
        )
        res, problem = (
            (None, call.problem) if call.problem else check_backup(call.out, self.n_envs, use)
        )
        if res is None:
            self._safe_stop(use, str(problem))
            return call.elapsed_s
        if res.rows_bad.any():
            self._safe_stop(res.rows_bad, "backup returned NaN or inf")
        ok = use & ~res.rows_bad
        clamped, why = self.envelope.clamp(res.action, meas, ok)
        action[ok] = clamped[ok]
        for i in np.flatnonzero(ok):
            phase[i] = res.phase[i]
            if res.unrecoverable[i] is not None:
                self._unrecoverable[i] = res.unrecoverable[i]
            if why[i] is not None:
                notes[i] = _join(notes[i], f"backup clamped: {why[i]}")
                level = logging.DEBUG if self._clamp_logged[i] else logging.WARNING
                log.log(level, "env %d: backup command clamped into the envelope: %s", i, why[i])
                self._clamp_logged[i] = True
        return call.elapsed_s

    def _finish(
        self,
        action: np.ndarray,
        meas: Measurement,
        holding: np.ndarray,
        hold_reason: list[str | None],
        notes: list[str | None],
        phase: list[str | None],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Hold where needed, pass everything through the final gate, commit; `(action, valid)`."""
        valid = np.ones(self.n_envs, dtype=bool)
        if holding.any():
            held, valid = self.envelope.hold(meas, holding)
            action[holding] = held[holding]
            for i in np.flatnonzero(holding):
                phase[i] = "hold"
                notes[i] = _join(notes[i], f"hold: {hold_reason[i]}")
        gate = self.envelope.verify(action, meas)
        late = np.array([g is not None for g in gate], dtype=bool)
        if late.any():  # cannot happen by construction; if it does, it must not leave
            for i in np.flatnonzero(late):
                log.error(
                    "env %d: command failed the final envelope gate (%s); holding", i, gate[i]
                )
                self._safe_stop(np.arange(self.n_envs) == i, f"final envelope gate: {gate[i]}")
                hold_reason[i] = f"final envelope gate: {gate[i]}"
                notes[i] = _join(notes[i], f"hold: {hold_reason[i]}")
                phase[i] = "hold"
            held, v2 = self.envelope.hold(meas, late)
            action[late] = held[late]
            valid &= v2
            holding = holding | late
        self.envelope.commit(action, valid, holding)
        return action, valid

    # ------------------------------------------------------------------ the odd cases

    def _foreign_step(self, obs: Any, state: Any, n: int) -> tuple[np.ndarray, ShieldInfo]:
        """A step whose batch size is not the one `reset` set: hold every row of it."""
        obs_arr, problem = real_array(obs, "observation", (n, OBS_DIM))
        meas = self.envelope.measure(None if problem else obs_arr, state, n, track=False)
        reason = (
            f"step got {n} envs but the shield was reset for {self.n_envs}; call "
            f"shield.reset(n_envs={n}) first"
        )
        log.error("%s; holding every env", reason)
        action, valid = self.envelope.hold(meas, np.ones(n, bool))
        return action, self._hold_info(n, reason, valid)

    def _emergency(self, reason: str) -> tuple[np.ndarray, ShieldInfo]:
        """Last resort: the previous commands (home where none passed yet), flagged."""
        n = self.n_envs
        prev = self.envelope.previous
        valid = np.all(np.isfinite(prev), axis=1)
        action = np.where(valid[:, None], prev, 0.0)
        action[~valid, :7] = self.limits.home
        for i in range(n):
            self._fault_one(i, reason)
        self._switched[:] = True
        self._hold[:] = True
        return action, self._hold_info(n, reason, valid)

    def _hold_info(self, n: int, reason: str, valid: np.ndarray) -> ShieldInfo:
        a = len(self.components)
        return ShieldInfo(
            source=[HOLD] * n,
            switched=np.ones(n, bool),
            switch_step=np.zeros(n, dtype=np.int64),
            sigma2=np.full((n, a), np.nan),
            flagged=np.zeros((n, a), bool),
            counts=np.zeros((n, a), np.int64),
            phase=["hold"] * n,
            fault=[reason] * n,
            unrecoverable=[None] * n,
            step=np.zeros(n, dtype=np.int64),
            envelope=[f"hold: {reason}"] * n,
            hold_reason=[reason] * n,
            command_valid=np.asarray(valid, bool),
        )

    # ------------------------------------------------------------------ helpers

    def _call(self, what: str, fn: Any, budget: float | None) -> Any:
        if budget is not None and self._first_call.get(what):
            budget = max(budget, self.config.first_call_budget_s)
        self._first_call[what] = False
        return self._guard_calls.call(what, fn, budget)

    def _saturate_gripper(self, action: np.ndarray, rows: np.ndarray) -> list[int]:
        """Clip, in place, learned gripper widths within `gripper_saturation_m` of the range
        (a saturated 'open' or 'closed', not a fault); the envs it touched."""
        tol = self.config.envelope.gripper_saturation_m
        top = self.envelope.limits.gripper_max
        w = action[:, ACTION_DIM - 1]
        with np.errstate(invalid="ignore"):
            near = rows & (((w > top) & (w <= top + tol)) | ((w < 0.0) & (w >= -tol)))
        action[near, ACTION_DIM - 1] = np.clip(w[near], 0.0, top)
        return [int(i) for i in np.flatnonzero(near)]

    def _latches(self) -> bool:
        return bool(self.switcher.latch)

    def _faulted(self) -> np.ndarray:
        return np.array([f is not None for f in self._fault], dtype=bool)

    def _enter_backup(self, envs: np.ndarray) -> None:
        new = np.asarray(envs, bool) & ~self._switched
        if not new.any():
            return
        self._switched |= new
        self._switch_step[new] = self._step[new]
        try:
            self.backup.reset(mask=new)  # it re-infers its phase from the state
        except Exception as exc:
            self._safe_stop(new, f"backup.reset raised {type(exc).__name__}: {exc}")

    def _safe_stop(self, envs: np.ndarray, problem: str) -> None:
        """The backup failed for `envs`: they hold for the rest of the episode."""
        log.error("backup failed, holding env(s) %s: %s", np.flatnonzero(envs).tolist(), problem)
        for i in np.flatnonzero(envs):
            earlier = self._fault[i]
            stop = f"safe stop: {problem}"
            self._fault[i] = f"{earlier}; {stop}" if earlier else stop
        self._hold |= np.asarray(envs, bool)
        self._switched |= np.asarray(envs, bool)

    def _fault_one(self, i: int, reason: str) -> None:
        if self._fault[i] is None:
            self._fault[i] = reason
            log.warning("env %d: %s; handing over to the backup", i, reason)

    def _fault_envs(self, envs: np.ndarray, reason: str) -> None:
        envs = np.asarray(envs, dtype=bool)
        if not envs.any():
            return
        for i in np.flatnonzero(envs):
            self._fault_one(int(i), reason)
        self._enter_backup(envs)


def _join(earlier: str | None, note: str) -> str:
    """Several envelope notes of one step, in order (e.g. learned rejected; backup clamped)."""
    return f"{earlier}; {note}" if earlier else note


def _rows(obs: Any, state: Any) -> int | None:
    """The batch size a step was given: the observation's rows, else the state's."""
    for value in (obs, getattr(state, "joint_pos", None)):
        shape = getattr(value, "shape", None)
        if isinstance(shape, tuple) and len(shape) >= 1 and isinstance(shape[0], int):
            return int(shape[0])
    return None
