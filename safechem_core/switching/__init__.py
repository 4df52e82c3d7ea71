"""The peak-window switcher (paper Eq. 7 + the "more than two components" vote)."""

from __future__ import annotations

from .detect import Detection, detect
from .switcher import PeakWindowSwitcher
from .window import CrossingWindow

__all__ = ["CrossingWindow", "Detection", "PeakWindowSwitcher", "detect"]
