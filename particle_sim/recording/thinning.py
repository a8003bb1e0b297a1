"""Thinning a recorded stream to a rate (``record.cloud_rate``): which frames are kept."""

from __future__ import annotations

__all__ = ["FrameThinner"]

EARLY = 1e-6  # a frame this fraction of a period early is on time (sums of float steps)


class FrameThinner:
    """Keeps one frame per ``1 / rate`` seconds of a clock (wall time for the node, log time =
    simulated time for ``particle-sim run``); ``rate`` 0 keeps every frame.

    The schedule advances by whole periods while frames come in time, so the mean kept rate is
    ``rate`` exactly for any frame rate above it; after a gap longer than a period it restarts
    from the frame that ends the gap.
    """

    def __init__(self) -> None:
        self._next: float | None = None

    def keep(self, t: float, rate: float) -> bool:
        """Whether the frame at time ``t`` (s) is kept at ``rate`` (Hz)."""
        if rate <= 0.0:
            self._next = None
            return True
        period = 1.0 / rate
        if self._next is not None and t < self._next - EARLY * period:
            return False
        on_time = self._next is not None and t - self._next < period
        self._next = self._next + period if on_time else t + period
        return True
