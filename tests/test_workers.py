"""The harnesses' worker processes start with their allocator settings."""

import os

from experiments.workers import HEAP_SETTINGS, MMAP_MAX, TRIM_THRESHOLD, worker_pool


def _environment(names):
    return [os.environ.get(name) for name in names]


def test_workers_allocate_from_the_heap_and_keep_what_they_free(monkeypatch):
    names = list(HEAP_SETTINGS)
    for name in names:  # absent, and restored afterwards
        monkeypatch.setenv(name, "")
        monkeypatch.delenv(name)
    with worker_pool(1) as pool:
        seen = pool.submit(_environment, names).result()
    assert dict(zip(names, seen, strict=True)) == {MMAP_MAX: "0", TRIM_THRESHOLD: str(2**34)}


def test_a_setting_of_the_callers_own_is_kept(monkeypatch):
    monkeypatch.setenv(MMAP_MAX, "65536")
    monkeypatch.setenv(TRIM_THRESHOLD, "131072")
    with worker_pool(1) as pool:
        seen = pool.submit(_environment, [MMAP_MAX, TRIM_THRESHOLD]).result()
    assert seen == ["65536", "131072"]
