"""The registered ``any-of`` and ``all-of`` switchers: votes of registered switchers combined.

Each child is built through the plugin host from its name and config, so any registered
switcher (a third-party one included) can take part. At every step each child votes with its
un-latched decision: ``score >= 1`` where the child exposes a score (the `SwitchDecision`
contract makes that exactly its un-latched vote), else its `switch`. ``any-of`` switches when
one child votes, ``all-of`` when every child does at the same step; the combination latches
on its own (`latch`), whatever the children's settings.

How false alarms compose (`false_alarm_bound`): if child c fires on a nominal episode with
probability at most p_c, ``any-of`` fires with probability at most min(1, sum p_c) (the union
bound, whatever the dependence between the children) and ``all-of`` with at most min p_c
(all of them fire only where the rarest does; simultaneous votes are rarer still).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from ..errors import ConfigError
from ..interfaces import SwitchDecision, Switcher
from ..schemas import CombinedSwitcherConfig
from ._batch import BatchState


class CombinedSwitcher(Switcher):
    """The base of ``any-of`` / ``all-of``: children built by the host, one vote per step.

    The decision: `switch` from the combined vote (latched if `latch`); `score` the maximum
    (``any-of``) or minimum (``all-of``) of the children's scores, a child without a score
    counting 1.0 when it votes and 0.0 otherwise, so ``score >= 1`` is again exactly the
    un-latched vote; `flagged` the components any child flags; `counts` the largest count any
    child reports per component. `needs_obs` is True when a child needs the observation.

    Args:
        config: the validated settings (default: peak-window and progress with their defaults).
    """

    #: "any" or "all"
    mode: ClassVar[str] = "any"
    #: True on the class, so that a host reading ``type(sw).needs_obs`` passes obs (which is
    #: harmless: children that do not need it never see it); each instance says exactly
    #: whether one of its children needs it
    needs_obs = True

    def __init__(self, config: CombinedSwitcherConfig | None = None) -> None:
        from ..plugins import get_host  # the host imports the builtins, which import us

        self.config = config if config is not None else CombinedSwitcherConfig()
        self.latch = self.config.latch
        host = get_host()
        self.switchers: list[Switcher] = []
        for i, ref in enumerate(self.config.switchers):
            child = host.create("switcher", ref.name, **ref.config)
            if not isinstance(child, Switcher):
                raise ConfigError(
                    f"{self.mode}-of switchers[{i}] = {ref.name!r} built a "
                    f"{type(child).__name__}, not a Switcher. Fix: name a registered switcher."
                )
            self.switchers.append(child)
        self.needs_obs = any(c.needs_obs for c in self.switchers)
        self._state = BatchState(f"{type(self).__name__}", self.config.latch)

    @property
    def switch_step(self) -> np.ndarray:
        """`(n_envs,)` int: the step (0-based, since the env's reset) of its first switch, -1."""
        return self._state.switch_step.copy()

    @property
    def switched(self) -> np.ndarray:
        return self._state.switched.copy()

    def __repr__(self) -> str:
        inner = ", ".join(repr(c) for c in self.switchers)
        return f"{type(self).__name__}([{inner}], latch={self.config.latch})"

    @staticmethod
    def false_alarm_bound(child_rates: Sequence[float]) -> float:
        """The combination's false-alarm rate from the children's (see the subclasses)."""
        raise NotImplementedError

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Forget all envs (setting the batch size to `n_envs` if given), or those in `mask`."""
        self._state.reset(n_envs, mask)
        for child in self.switchers:
            child.reset(n_envs=n_envs, mask=mask)

    def update(
        self, sigma2: np.ndarray, theta: np.ndarray, obs: np.ndarray | None = None
    ) -> SwitchDecision:
        """Advance every child (with `obs` where it needs it) and combine their votes."""
        n, a = self._state.check_step(sigma2, theta)
        decisions = [child.decide(sigma2, theta, obs=obs) for child in self.switchers]
        scores = np.stack([_vote_score(d, n) for d in decisions])  # (children, n_envs)
        score = scores.max(axis=0) if self.mode == "any" else scores.min(axis=0)
        flagged = np.zeros((n, a), dtype=bool)
        counts = np.zeros((n, a), dtype=np.int64)
        for d in decisions:
            flagged |= np.asarray(d.flagged, dtype=bool)
            np.maximum(counts, np.asarray(d.counts, dtype=np.int64), out=counts)
        switch = self._state.vote(score >= 1.0)
        return SwitchDecision(flagged=flagged, counts=counts, switch=switch, score=score)


def _vote_score(d: SwitchDecision, n: int) -> np.ndarray:
    """A child's un-latched vote as a score: its own score, or 1.0 / 0.0 from its switch."""
    if d.score is not None:
        out = np.asarray(d.score, dtype=np.float64)
    else:
        out = np.asarray(d.switch, dtype=bool).astype(np.float64)
    if out.shape != (n,):
        raise ConfigError(f"a child switcher's score has shape {out.shape}, expected ({n},)")
    return out


class AnyOfSwitcher(CombinedSwitcher):
    """``any-of``: switch when at least one child votes to (the union of their alarms)."""

    mode = "any"

    @staticmethod
    def false_alarm_bound(child_rates: Sequence[float]) -> float:
        """min(1, sum of the children's false-alarm rates): the union bound.

        It holds whatever the dependence between the children; it is tight when their false
        alarms fall on disjoint episodes.
        """
        return min(1.0, float(sum(_rates(child_rates))))


class AllOfSwitcher(CombinedSwitcher):
    """``all-of``: switch when every child votes to at the same step."""

    mode = "all"

    @staticmethod
    def false_alarm_bound(child_rates: Sequence[float]) -> float:
        """min of the children's false-alarm rates.

        An episode where all children vote together is one where each fires, so it is no
        more frequent than the rarest child's alarms; it is tight when the others fire
        wherever (and whenever) the rarest does.
        """
        return float(min(_rates(child_rates)))


def _rates(child_rates: Sequence[float]) -> list[float]:
    rates = [float(r) for r in child_rates]
    if not rates:
        raise ConfigError("child_rates is empty. Fix: pass one false-alarm rate per child.")
    bad = [r for r in rates if not 0.0 <= r <= 1.0]
    if bad:
        raise ConfigError(f"child_rates {rates}: rates must lie in [0, 1]; got {bad}.")
    return rates


__all__ = ["AllOfSwitcher", "AnyOfSwitcher", "CombinedSwitcher"]
