"""harness.malloc: large freed blocks are kept, so reallocating them costs no page faults."""

import subprocess
import sys

import pytest

PROBE = """
import resource, sys
import torch
if sys.argv[1] == "tuned":
    from harness.malloc import keep_freed_memory
    assert keep_freed_memory() and keep_freed_memory()  # idempotent
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
x = torch.ones(16 * 2**20)  # 64 MiB, above glibc's largest mmap threshold
for _ in range(3):
    y = x.sub(0.5)
    del y
before = faults()
for _ in range(10):  # what an update does: the same large shapes, allocated and freed again
    y = x.sub(0.5)
    del y
print(faults() - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_keeping_freed_memory_removes_the_page_faults_of_reallocation():
    def faults(mode: str) -> int:
        out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
        return int(out.stdout.strip())

    default, tuned = faults("default"), faults("tuned")
    assert default >= 10 * 16_000  # every 64 MiB result faulted in again, 4 KiB page by page
    assert tuned < default / 2  # measured: 163,850 against 49,152
