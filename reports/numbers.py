"""The one way report text writes a number (report.md, report.html, the checks' and the derived
arms' lines); CSV and JSON keep full precision and are written elsewhere."""

from __future__ import annotations

import math


def fmt(x, digits=4) -> str:
    """A number in report text (report.md, report.html, the checks' and variants' lines): ``digits``
    significant figures; from 1e4 up in thousands (k) and from 1e6 in millions (M), whole numbers
    exactly (frame counts); n/a where there is no value."""
    if x is None:
        return "n/a"
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    ax, whole = abs(x), float(x).is_integer()
    if ax >= 1e6:
        return f"{x / 1e6:g}M" if whole else f"{x / 1e6:.{max(1, digits - 1)}g}M"
    if ax >= 1e4:
        return f"{x / 1e3:g}k" if whole else f"{x / 1e3:.{digits}g}k"
    return f"{x:.{digits}g}"
