"""
Per-key throttling of repeated log messages (pure; never imports rclpy).

Why not rclpy's ``throttle_duration_sec``: an rclpy logger call costs ~200 us even when the
throttle then suppresses it (it first inspects the caller's frames and resolves its source
path), so a warning issued on every out-of-limits sample would by itself take 80 % of a core
at 4,000 samples a second. And rclpy throttles per call site, so a flood of one reason would
hide the first occurrence of another. Here the decision costs a dict lookup, and only a
message that will be printed reaches the logger.
"""

import math
import time
from typing import Callable, Dict, Hashable


class Throttle:
    """
    Says whether a message of a key may be logged now: at most once per ``period_s``.

    ``clock`` returns seconds (monotonic by default; a test passes its own).
    """

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic):
        if not period_s >= 0.0:
            raise ValueError(f'period_s must be >= 0, got {period_s!r}')
        self.period_s = float(period_s)
        self._clock = clock
        self._last: Dict[Hashable, float] = {}

    def ready(self, key: Hashable) -> bool:
        """Return True, and restart the key's period, if its last message is ``period_s`` old."""
        now = self._clock()
        if now - self._last.get(key, -math.inf) >= self.period_s:
            self._last[key] = now
            return True
        return False
