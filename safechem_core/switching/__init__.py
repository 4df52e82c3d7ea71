"""Switchers: the peak-window detector (paper Eq. 7 + the vote), progress, and combinations."""

from __future__ import annotations

from .combine import AllOfSwitcher, AnyOfSwitcher, CombinedSwitcher
from .detect import Detection, detect
from .progress import ProgressSwitcher, stall_steps
from .switcher import PeakWindowSwitcher
from .window import CrossingWindow

__all__ = [
    "AllOfSwitcher",
    "AnyOfSwitcher",
    "CombinedSwitcher",
    "CrossingWindow",
    "Detection",
    "PeakWindowSwitcher",
    "ProgressSwitcher",
    "detect",
    "stall_steps",
]
