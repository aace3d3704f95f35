"""Numbers in messages."""

from __future__ import annotations

import math
from decimal import Decimal

# Up to this a count is written out with thousands separators (a run's step total is
# some 10^9-10^12); beyond it, written out it is dozens to hundreds of digits (a speed of
# 1e-300 km/h makes a 400-digit step count) and says no more than its magnitude.
EXACT_BELOW = 10**15


def count(n) -> str:
    """A count for a message: '1,336,020', or '1.16e+398' from EXACT_BELOW up (and 'inf',
    'nan' as such). An int too long for str() (over 4300 digits) is formatted too."""
    if isinstance(n, float) and not math.isfinite(n):
        return str(n)
    if abs(n) < EXACT_BELOW:
        return f"{round(n):,}"
    return format(Decimal(n), ".3g")  # (exact for any int, no str() digit limit)
