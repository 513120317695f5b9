"""The published tables are what ``report`` renders from the published records, not retyped."""

from __future__ import annotations

from pathlib import Path

import pytest

from lit_attention.report.record_store import RECORDS_FILE, load_all
from lit_attention.report.tables import HEADLINE_BLOCK, render_headline, write_report

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


@pytest.mark.slow
def test_docs_results_are_the_report_of_docs_records(tmp_path):
    store = ROOT / "docs" / "records.jsonl"
    written = write_report([store], tmp_path, log=lambda _: None)
    tables = sorted(p.name for p in written if p.suffix == ".md" and p.name != "headline.md")
    assert tables == sorted(p.name for p in RESULTS.glob("*.md") if p.name != "headline.md")
    figures = sorted(p.name for p in written if p.suffix == ".png")
    assert figures == sorted(p.name for p in RESULTS.glob("*.png"))  # none left from before
    for name in tables:
        assert (tmp_path / name).read_text() == (RESULTS / name).read_text(), name
    assert (tmp_path / RECORDS_FILE).read_text() == store.read_text()  # nothing lost or added
    records, _ = load_all([store])
    headline = render_headline(records, RESULTS)
    assert (RESULTS / "headline.md").read_text() == f"## Headline results\n\n{headline}"
    start, end = HEADLINE_BLOCK
    readme = (ROOT / "README.md").read_text()
    assert readme.split(start + "\n")[1].split(end)[0] == render_headline(records, ROOT)
