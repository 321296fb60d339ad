"""A robot's own clock (offset, rate, drift): what its think time, time-outs and latency queue run on."""

from __future__ import annotations

import time


class RobotClock:
    """A robot's own clock, in simulated seconds: start offset, rate factor, linear drift.

    ``now() = offset + speedup * rate * (e + drift * speedup * e**2 / 2)`` with ``e`` the wall
    seconds since the clock started: the rate itself changes by ``drift`` per simulated second.
    """

    def __init__(self, speedup: float, rate: float = 1.0, drift: float = 0.0, offset: float = 0.0) -> None:
        self.speedup, self.rate, self.drift, self.offset = float(speedup), float(rate), float(drift), float(offset)
        self._m0 = time.monotonic()

    def _e(self) -> float:
        return time.monotonic() - self._m0

    def now(self) -> float:
        e = self._e()
        return self.offset + self.speedup * self.rate * (e + 0.5 * self.drift * self.speedup * e * e)

    def current_rate(self) -> float:
        return self.rate * (1.0 + self.drift * self.speedup * self._e())

    def wall(self, robot_seconds: float) -> float:
        """Wall seconds that ``robot_seconds`` of this clock take from now."""
        r = self.speedup * max(self.current_rate(), 1e-6)
        return max(0.0, float(robot_seconds)) / r


