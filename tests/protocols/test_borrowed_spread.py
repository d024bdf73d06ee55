"""Borrowed spreads (``Expected.borrowed_relative_sd``): each figure recomputed from the data its
``borrowed_from`` names, and never read by a verdict, only by the row's operating figures."""

from __future__ import annotations

import numpy as np
import pytest

import protocols
from protocols import ProtocolError
from reports import calibration as K
from reports import checks as C
from reports import report as rep


def _borrowed(paper: str) -> list[protocols.Check]:
    return [c for c in protocols.load_paper(paper).checks if c.expected.borrowed_relative_sd is not None]


def test_redq_borrows_the_median_steps_spread_of_the_shipped_per_seed_crossings():
    cvs = []
    for paper in ("drqv2", "drq"):
        for c in protocols.load_paper(paper).checks:
            if c.kind == "steps_to_threshold" and c.expected.per_seed:
                x = np.asarray(c.expected.per_seed, float)
                crossed = x[~np.asarray(c.expected.per_seed_censored or [False] * x.size)]
                cvs.append(crossed.std(ddof=1) / crossed.mean())
    assert len(cvs) == 30
    checks = _borrowed("redq")
    assert len(checks) == 8 and {c.kind for c in checks} == {"steps_to_threshold"}
    assert {c.expected.borrowed_relative_sd for c in checks} == {round(float(np.median(cvs)), 2)}


def test_rad_borrows_the_median_spread_of_its_own_cells_that_carry_one():
    proto = protocols.load_paper("rad")
    rel = [c.expected.spread / c.expected.value for c in proto.checks
           if c.arm == "rad-translate" and c.kind == "value" and c.expected.spread]
    assert len(rel) == 8
    checks = _borrowed("rad")
    assert len(checks) == 4 and all(c.arm == "rad-translate" and c.expected.spread is None for c in checks)
    assert {c.expected.borrowed_relative_sd for c in checks} == {round(float(np.median(rel)), 2)}


def test_no_verdict_reads_a_borrowed_spread():
    """The same seeds judged with and without the borrowed figure: the same verdict and interval."""
    from dataclasses import replace

    for c in _borrowed("rad"):
        bare = replace(c, expected=replace(c.expected, borrowed_relative_sd=None, borrowed_from=""))
        x = np.array([c.expected.value - 5.0, c.expected.value + 3.0, c.expected.value + 1.0, c.expected.value])
        a = C.value_check(x, rep.reference(c.expected), c.band, c.statistic)
        b = C.value_check(x, rep.reference(bare.expected), bare.band, bare.statistic)
        assert (a.verdict, a.ci95, a.reason) == (b.verdict, b.ci95, b.reason)
        assert K.operating(c, 10)["power"] is not None and K.operating(bare, 10)["power"] is None


def test_the_redq_rows_state_that_a_slower_redq_passes_often():
    """The +-50% bands (issue 27): with the borrowed spread, a REDQ 20% slower reads replicated in
    a sizeable share of sweeps at 10 seeds; the row states it rather than hiding it."""
    c = next(c for c in _borrowed("redq") if c.id == "redq/Ant-v5/redq/steps@5000")
    ops = K.operating(c, 10)
    assert ops["spread_model"] == "borrowed" and "borrowed: 0.32 x the expected value" in ops["spread_source"]
    assert ops["wrong_effect"].startswith("20% slower") and ops["false_replicated"] > 0.2
    assert ops["power"] > ops["false_replicated"]


@pytest.mark.parametrize("extra, message", [
    ('borrowed_relative_sd = 0.3', "go together"),
    ('borrowed_relative_sd = 0.3, borrowed_from = "x", spread = 5', "only where the paper publishes none"),
    ('borrowed_relative_sd = -1, borrowed_from = "x"', r"in \(0, 10\)"),
])
def test_a_borrowed_spread_is_sourced_and_only_where_none_is_published(tmp_path, extra, message):
    text = protocols.load_paper("redq").path.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("expected = {") and "borrowed_relative_sd" in ln)
    head = line.split(", borrowed_relative_sd")[0]
    bad = text.replace(line, f"{head}, {extra} }}", 1)
    path = tmp_path / "redq.toml"
    path.write_text(bad)
    with pytest.raises(ProtocolError, match=message):
        protocols.load(path)


def test_the_seeds_a_withheld_row_asks_for_read_the_rows_own_power():
    """seeds_for_goal reads stated_power, which must be the power operating() states at each count."""
    c = next(c for c in _borrowed("redq") if c.id == "redq/Ant-v5/redq/steps@5000")
    for n in (5, 6, 8):
        assert K.stated_power(c, n) == K.operating(c, n)["power"]
    need = K.seeds_for_goal(c, 5)
    assert need is not None and K.operating(c, need)["power"] >= K.POWER_GOAL > K.operating(c, need - 1)["power"]
