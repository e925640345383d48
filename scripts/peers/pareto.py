"""The non-dominated set of every evaluation of a run (minimisation), kept as the run goes, so
that the runner writes out a few hundred points per run instead of all 20,000."""

import numpy as np


class Archive:
    def __init__(self, objectives):
        self.points = np.empty((0, objectives))

    def offer(self, f):
        """Adds `f` unless a point of the archive dominates or equals it; removes those it
        dominates."""
        f = np.asarray(f, dtype=float)
        p = self.points
        if len(p) and np.any(np.all(p <= f, axis=1)):
            return
        dominated = np.all(f <= p, axis=1) & np.any(f < p, axis=1)
        self.points = np.vstack([p[~dominated], f])
