"""The one number formatter of report text (reports/numbers.py): the rules the md, html, checks,
suite and derived-arm lines all read by."""

import math

import pytest

from reports.numbers import fmt


@pytest.mark.parametrize("x,digits,text", [
    (None, 4, "n/a"), (math.nan, 4, "nan"), (math.inf, 4, "inf"), (-math.inf, 4, "-inf"),
    (3.14159, 4, "3.142"), (3.14159, 3, "3.14"), (-0.000123456, 4, "-0.0001235"),
    (9999.4, 4, "9999"), (12345.6, 4, "12.35k"), (-12345.6, 4, "-12.35k"),
    (123456, 4, "123.456k"),  # whole numbers (frame counts) exactly
    (100_000, 4, "100k"), (2_500_000, 4, "2.5M"), (2_512_345.5, 4, "2.51M"), (24_000_000, 2, "24M"),
])
def test_fmt(x, digits, text):
    assert fmt(x, digits) == text
