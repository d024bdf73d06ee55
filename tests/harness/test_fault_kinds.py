"""The README's fault counts by kind come from tests.harness.fault_kinds: every fault case has a kind."""

from tests.harness import fault_kinds


def test_every_fault_case_has_a_kind_and_the_counts_add_up():
    ids = fault_kinds.cases()
    assert len(ids) >= 100
    unplaced = [i for i in ids if fault_kinds.kind_of(i) is None]
    assert not unplaced, f"fault cases with no kind in tests/harness/fault_kinds.py: {unplaced}"
    assert sum(fault_kinds.counts(ids).values()) == len(ids)
