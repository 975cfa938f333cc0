"""The README and the documentation pages: every Python snippet runs, and the pages stay
the size of a user's guide."""

import re
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def snippets():
    for page in PAGES:
        for k, code in enumerate(FENCE.findall(page.read_text())):
            yield pytest.param(code, id=f"{page.relative_to(ROOT)}#{k}")


@pytest.mark.parametrize("code", list(snippets()))
def test_the_snippet_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # snippets that write files write them here
    torch.manual_seed(0)
    exec(compile(code, "<snippet>", "exec"), {"__name__": "__snippet__"})


def test_the_pages_have_snippets_and_stay_short():
    assert len(list(snippets())) >= 10
    assert len((ROOT / "README.md").read_text().splitlines()) <= 300
    assert len((ROOT / "docs" / "results.md").read_text().splitlines()) <= 600


def test_no_page_tells_history():
    history = re.compile(r"\bround [0-9]+|\bthis round\b|\brounds [0-9]", re.I)
    for page in PAGES:
        found = history.search(page.read_text())
        assert found is None, f"{page.name}: {found.group(0)!r}"
