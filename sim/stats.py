"""Small statistics for reporting scores: the mean with its standard error, and the Wilson score interval of a binomial
proportion.

Issue 8, item 6: every scored grasp reports p = the share of its perturbed trials that held the object (B > 0) with
a 95 % interval. The Wilson interval (Wilson 1927, "Probable inference, the law of succession, and statistical
inference", JASA 22:209–212; recommended over the Wald interval by Brown, Cai & DasGupta 2001, Statist. Sci.
16:101–133) stays inside [0, 1] and is not degenerate at 0/n or n/n: 10 of 10 gives [0.722, 1], not "1 ± 0".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile (two-sided 95 %)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval ``(low, high)`` for ``successes`` of ``n`` trials (default 95 %).

    ``centre = (k + z²/2) / (n + z²)``, ``half = z / (n + z²) · sqrt(k (n − k) / n + z²/4)``. Raises ValueError
    for n < 1 or k outside [0, n].
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, not {successes}/{n}")
    k, z2 = float(successes), z * z
    centre = (k + z2 / 2.0) / (n + z2)
    half = z / (n + z2) * math.sqrt(k * (n - k) / n + z2 / 4.0)
    return max(0.0, centre - half), min(1.0, centre + half)


def mean_se(values: Sequence[float]) -> tuple[float | None, float | None]:
    """``(mean, standard error)`` of a sample: SE = s/sqrt(n) with the sample standard deviation s (ddof = 1);
    ``(None, None)`` for no values and SE None for one value."""
    if not values:
        return None, None
    a = np.asarray(values, dtype=float)
    return float(a.mean()), (float(a.std(ddof=1) / math.sqrt(len(a))) if len(a) >= 2 else None)
