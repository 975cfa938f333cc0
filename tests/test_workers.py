"""The harnesses' worker processes start with their allocator settings."""

import os

from experiments.workers import HUGE_PAGES, MMAP_THRESHOLD, worker_pool


def _environment(names):
    return [os.environ.get(name) for name in names]


def test_workers_start_on_huge_pages_with_a_fixed_mmap_threshold(monkeypatch):
    for name in (HUGE_PAGES, MMAP_THRESHOLD):  # absent, and restored afterwards
        monkeypatch.setenv(name, "")
        monkeypatch.delenv(name)
    with worker_pool(1) as pool:
        seen = pool.submit(_environment, [HUGE_PAGES, MMAP_THRESHOLD]).result()
    assert seen == ["1", str(2**20)]


def test_a_setting_of_the_callers_own_is_kept(monkeypatch):
    monkeypatch.setenv(HUGE_PAGES, "0")
    monkeypatch.setenv(MMAP_THRESHOLD, "65536")
    with worker_pool(1) as pool:
        seen = pool.submit(_environment, [HUGE_PAGES, MMAP_THRESHOLD]).result()
    assert seen == ["0", "65536"]
