"""95 % intervals of the proportions every table reports (accuracies, attack success rates).

With a few dozen held-out scenes one scene moves a figure by several points, so every figure
carries the Wilson score interval (Wilson 1927) of its proportion: unlike the normal
approximation it stays inside [0, 1] and is sound at 0 and 1 successes and for small counts,
which are exactly the figures these tables hold (ASR 0 % of 30 scenes is not "no risk").
"""

from __future__ import annotations

import math

Z_95 = 1.959963984540054
"""The standard normal's 97.5 % quantile: a two-sided 95 % interval."""


def wilson_interval(successes: float, trials: float, z: float = Z_95) -> list[float]:
    """[low, high] of the Wilson score interval of successes / trials (counts may be means over
    seeds, so they need not be integers); [0, 1] when there is no trial."""
    if trials <= 0:
        return [0.0, 1.0]
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return [max(0.0, centre - half), min(1.0, centre + half)]
