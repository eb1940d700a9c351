"""A live meshcat view as an episode step callback (`sim.episode.EpisodeSim.run(callbacks)`)."""

from __future__ import annotations

import time
from typing import Any


class LivePlayback:
    """Calls `viewer.update(data, arrows)` on every `every`-th log row (25 Hz with the 50 Hz log)
    and, with `realtime`, sleeps so that the simulated time does not run ahead of the wall clock."""

    def __init__(self, viewer: Any, realtime: bool = True, every: int = 2):
        self.viewer, self.realtime, self.every = viewer, bool(realtime), max(1, int(every))
        self._calls = 0
        self._wall0_s: float | None = None

    def __call__(self, data: Any, t_s: float, arrows: Any = None) -> None:
        if self._wall0_s is None:
            self._wall0_s = time.perf_counter() - t_s
        calls, self._calls = self._calls, self._calls + 1
        if calls % self.every:
            return
        self.viewer.update(data, arrows)
        if self.realtime:
            lag_s = t_s - (time.perf_counter() - self._wall0_s)
            if lag_s > 0:
                time.sleep(lag_s)
