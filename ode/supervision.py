"""Which exemplar frame supervises an iteration of Alg. 1, and at which time.

Iteration k of a refresh cycle of length R: k = 0 supervises t_S with the first frame; k = 1..R-1 the k-th of R-1
equal strata of the training time range [first frame, last frame] (all of [t_S, t_E] unless the run trains on the
first part only, ``until``).

Dense exemplars (every frame) draw a time uniformly in the stratum and supervise with the frame shown at that time.
Sparse key frames (``keyframes``) would then supervise most times with the wrong frame, so the strata divide the key
frames instead: a key frame is drawn from those of stratum k and supervises at its own time; the cycle is at most as
long as there are key frames (R' = min(R, K)), so every stratum holds one at least and the times still increase.
"""

from __future__ import annotations

import dataclasses

from .exemplar import Exemplar


@dataclasses.dataclass(frozen=True)
class Supervision:
    exemplar: Exemplar  # the training frames and their increasing times
    sparse: bool  # key frames: supervise at frame times only

    @property
    def times(self):
        return self.exemplar.times

    def refresh(self, refresh: int) -> int:
        """The refresh rate actually used for a phase's R."""
        return min(refresh, len(self.times)) if self.sparse else refresh

    def pick(self, k: int, refresh: int, u: float) -> tuple[float, int]:
        """(time, frame index) for step k of a cycle of ``refresh`` (from :meth:`refresh`), u uniform in [0, 1)."""
        if k == 0:
            return float(self.times[0]), 0
        if self.sparse:
            later = len(self.times) - 1
            lo, hi = (k - 1) * later // (refresh - 1), k * later // (refresh - 1)
            j = 1 + lo + min(int(u * (hi - lo)), hi - lo - 1)
            return float(self.times[j]), j
        t0, t1 = float(self.times[0]), float(self.times[-1])
        t = t0 + (t1 - t0) / (refresh - 1) * (k - 1 + u)
        return t, int(self.exemplar.index_at(t))
