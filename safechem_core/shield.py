"""The Shield: estimator -> switcher -> backup, per step, fail-safe.

Per env, the ensemble's mean action acts until the switcher fires; from then on the backup
acts (the switch latches for the episode unless the switcher is configured otherwise). Anything
that goes wrong on the learned path (the estimator raises, returns NaN / inf or the wrong shape,
overruns its time budget, the observation itself is bad) sends the affected envs to the backup
and is recorded; if the backup fails too, the Shield commands a hold: the current joint
positions with the gripper unchanged. `step` never raises for a runtime fault.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ConfigError
from .interfaces import BackupController, EstimatorOutput, Switcher, TaskState, UncertaintyEstimator
from .layout import ACTION_DIM, OBS_DIM
from .schemas import ShieldConfig, Thresholds

log = logging.getLogger("safechem.shield")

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

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict view (e.g. to merge into an env's `info`)."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


class _Watchdog:
    """One daemon worker thread that runs the estimator, so a step can stop waiting for it.

    A daemon thread (not a ThreadPoolExecutor's) so that an estimator hung for good can never
    keep the process from exiting.
    """

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[tuple[cf.Future[Any], Any, Any] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(
            target=self._work, name="safechem-estimator-watchdog", daemon=True
        )
        self._thread.start()

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            future, fn, arg = job
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(fn(arg))
                except BaseException as exc:  # handed to the caller through the future
                    future.set_exception(exc)

    def submit(self, fn: Any, arg: Any) -> cf.Future[Any]:
        future: cf.Future[Any] = cf.Future()
        self._jobs.put((future, fn, arg))
        return future

    def close(self) -> None:
        self._jobs.put(None)


class Shield:
    """Composes an estimator, a switcher and a backup into one fail-safe controller.

    Args:
        estimator: the learned policy with its uncertainty (`UncertaintyEstimator`).
        switcher: decides when to hand over (`Switcher`), e.g. ``create("switcher",
            "peak-window")``.
        backup: finishes the task (`BackupController`).
        thresholds: calibrated `Thresholds`; None (or ``config.disabled``) never switches on
            uncertainty (the ensemble-alone baseline) but still hands over on faults.
        config: `ShieldConfig` (quantile, monitored components, step budget); keyword
            overrides (``quantile=0.99``) are applied on top.

    Raises:
        CheckpointError: the thresholds were calibrated for another checkpoint.
        ConfigError: the quantile or components do not fit the thresholds or the estimator.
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
            thresholds.check_checkpoint(getattr(estimator, "checkpoint_hash", None))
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
        self._pool: _Watchdog | None = None
        self._pending: cf.Future[EstimatorOutput] | None = None
        self.n_envs = 0
        self.reset(1)

    # ------------------------------------------------------------------ lifecycle

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Start new episodes: all envs (optionally changing `n_envs`) or those in `mask`."""
        if n_envs is not None:
            if n_envs < 1:
                raise ConfigError(f"n_envs={n_envs} must be >= 1")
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
        self._guard("estimator.reset", lambda: self.estimator.reset(mask=m))
        self._guard("switcher.reset", lambda: self.switcher.reset(mask=m))
        self._guard("backup.reset", lambda: self.backup.reset(mask=m))

    def close(self) -> None:
        """Stop the watchdog thread, if one was started."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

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
        """One control step for every env: `(action (n_envs, 8), ShieldInfo)`."""
        n = self.n_envs
        a_mon = len(self.components)
        obs_arr = np.asarray(obs, dtype=np.float64)
        sigma2_mon = np.full((n, a_mon), np.nan)
        learned_action = np.zeros((n, ACTION_DIM))
        member_actions = None
        est_time = 0.0

        # 1. the observation itself
        if obs_arr.shape != (n, OBS_DIM):
            self._fault_envs(
                np.ones(n, bool),
                f"observation has shape {obs_arr.shape}, expected ({n}, {OBS_DIM})",
            )
        else:
            bad = ~np.all(np.isfinite(obs_arr), axis=1)
            self._fault_envs(bad, "observation contains NaN or inf")

        # 2. the estimator (skipped once every env has left the learned policy for good)
        need_estimator = not (self._switched.all() and self._latches())
        if need_estimator and obs_arr.shape == (n, OBS_DIM):
            out, est_time, problem = self._call_estimator(np.nan_to_num(obs_arr))
            if problem is not None:
                self._fault_envs(np.ones(n, bool), problem)
            elif out is not None:
                learned_action = out.action
                member_actions = out.member_actions
                sigma2_mon = out.sigma2[:, self.components]
                rows_bad = ~(
                    np.all(np.isfinite(out.action), axis=1)
                    & np.all(np.isfinite(sigma2_mon), axis=1)
                )
                self._fault_envs(rows_bad, "estimator returned NaN or inf")

        # 3. the switcher
        if self.theta is not None and not self.config.disabled and need_estimator:
            try:
                # only a switcher that declares needs_obs is given the observation
                decision = self.switcher.decide(sigma2_mon, self.theta, obs=obs_arr)
                self._last_flagged = np.asarray(decision.flagged, dtype=bool)
                self._last_counts = np.asarray(decision.counts, dtype=np.int64)
                fire = np.asarray(decision.switch, dtype=bool) & ~self._switched
                self._enter_backup(fire)
                if not self._latches():
                    # a non-latching switcher may hand control back, except after a fault
                    back = self._switched & ~np.asarray(decision.switch, bool) & ~self._faulted()
                    self._switched[back] = False
            except Exception as exc:
                self._fault_envs(np.ones(n, bool), f"switcher raised {type(exc).__name__}: {exc}")

        # 4. the backup for every env that is switched and not holding
        action = learned_action.copy()
        phase: list[str | None] = [None] * n
        use_backup = self._switched & ~self._hold
        if use_backup.any():
            b_action, b_phase, b_reasons, problem = self._call_backup(state, obs_arr, use_backup)
            if problem is not None:
                log.error("backup failed, holding: %s", problem)
                for i in np.flatnonzero(use_backup):
                    earlier = self._fault[i]
                    stop = f"safe stop: {problem}"
                    self._fault[i] = f"{earlier}; {stop}" if earlier else stop
                self._hold[use_backup] = True
            else:
                assert b_action is not None
                action[use_backup] = b_action[use_backup]
                for i in np.flatnonzero(use_backup):
                    phase[i] = b_phase[i]
                    if b_reasons[i] is not None:
                        self._unrecoverable[i] = b_reasons[i]

        # 5. hold: current joints, gripper unchanged
        if self._hold.any():
            action[self._hold] = self._hold_action(state, obs_arr)[self._hold]
            for i in np.flatnonzero(self._hold):
                phase[i] = "hold"

        source = [
            HOLD if h else BACKUP if s else LEARNED for h, s in zip(self._hold, self._switched)
        ]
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
            member_actions=member_actions,
        )
        self._step += 1
        return action, info

    # ------------------------------------------------------------------ helpers

    def _latches(self) -> bool:
        return bool(getattr(self.switcher, "latch", True))

    def _faulted(self) -> np.ndarray:
        return np.array([f is not None for f in self._fault], dtype=bool)

    def _enter_backup(self, envs: np.ndarray) -> None:
        new = envs & ~self._switched
        if not new.any():
            return
        self._switched |= new
        self._switch_step[new] = self._step[new]
        try:
            self.backup.reset(mask=new)  # it re-infers its phase from the state
        except Exception as exc:
            reason = f"safe stop: backup.reset raised {type(exc).__name__}: {exc}"
            log.error(reason)
            self._hold |= new
            for i in np.flatnonzero(new):
                self._fault[i] = self._fault[i] or reason

    def _fault_envs(self, envs: np.ndarray, reason: str) -> None:
        envs = np.asarray(envs, dtype=bool)
        if not envs.any():
            return
        for i in np.flatnonzero(envs):
            if self._fault[i] is None:
                self._fault[i] = reason
                log.warning("env %d: %s; handing over to the backup", i, reason)
        self._enter_backup(envs)

    def _call_estimator(self, obs: np.ndarray) -> tuple[EstimatorOutput | None, float, str | None]:
        budget = self.config.step_budget_s
        t0 = time.perf_counter()
        if budget is None:
            try:
                out = self.estimator.predict(obs)
            except Exception as exc:
                return (
                    None,
                    time.perf_counter() - t0,
                    (f"estimator raised {type(exc).__name__}: {exc}"),
                )
        else:
            if self._pending is not None and not self._pending.done():
                return None, 0.0, "estimator still running from an earlier overrun (hung)"
            if self._pool is None:
                self._pool = _Watchdog()
            future = self._pool.submit(self.estimator.predict, obs)
            try:
                out = future.result(timeout=budget)
            except cf.TimeoutError:
                self._pending = future
                elapsed = time.perf_counter() - t0
                return (
                    None,
                    elapsed,
                    (
                        f"estimator overran its step budget ({elapsed * 1e3:.1f} ms > "
                        f"{budget * 1e3:.1f} ms)"
                    ),
                )
            except Exception as exc:
                return (
                    None,
                    time.perf_counter() - t0,
                    (f"estimator raised {type(exc).__name__}: {exc}"),
                )
        elapsed = time.perf_counter() - t0
        return out, elapsed, self._check_output(out)

    def _check_output(self, out: Any) -> str | None:
        n = self.n_envs
        if not isinstance(out, EstimatorOutput):
            return f"estimator returned {type(out).__name__}, not an EstimatorOutput"
        for name, expect in (("action", (n, ACTION_DIM)), ("sigma2", (n, ACTION_DIM))):
            arr = getattr(out, name)
            if not isinstance(arr, np.ndarray) or arr.shape[:1] != (n,) or arr.ndim != 2:
                shape = getattr(arr, "shape", None)
                return f"estimator {name} has shape {shape}, expected {expect}"
        if out.action.shape[1] != ACTION_DIM:
            return f"estimator action has shape {out.action.shape}, expected {(n, ACTION_DIM)}"
        if out.sigma2.shape[1] <= int(self.components.max()):
            return (
                f"estimator sigma2 has {out.sigma2.shape[1]} components; the shield "
                f"monitors {self.components.tolist()}"
            )
        return None

    def _call_backup(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray | None, list[str], list[str | None], str | None]:
        try:
            out = self.backup.act(state, obs, mask)
        except Exception as exc:
            return None, [], [], f"backup raised {type(exc).__name__}: {exc}"
        act = getattr(out, "action", None)
        if not isinstance(act, np.ndarray) or act.shape != (self.n_envs, ACTION_DIM):
            return (
                None,
                [],
                [],
                (
                    f"backup action has shape {getattr(act, 'shape', None)}, "
                    f"expected ({self.n_envs}, {ACTION_DIM})"
                ),
            )
        if not np.all(np.isfinite(act[mask])):
            return None, [], [], "backup returned NaN or inf"
        return act, list(out.phase), list(out.unrecoverable), None

    def _hold_action(self, state: TaskState, obs: np.ndarray) -> np.ndarray:
        """Current joint positions, gripper width unchanged (from the state; obs as fallback)."""
        hold = np.zeros((self.n_envs, ACTION_DIM))
        try:
            hold[:, :7] = state.joint_pos
            hold[:, 7] = np.sum(state.finger_pos, axis=1)
        except Exception:  # a broken state record: fall back to the observation
            hold[:, :7] = obs[:, 9:16]
            hold[:, 7] = obs[:, 7:9].sum(axis=1)
        return np.nan_to_num(hold)
