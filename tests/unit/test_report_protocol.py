"""The Figure 2 report says where the protocol it followed is written down."""
import re
from pathlib import Path

from jointsom.paper.report import build_report

ROOT = Path(__file__).resolve().parents[2]


def test_the_report_names_the_document_that_holds_the_protocol(tmp_path):
    build_report(tmp_path, [])
    lines = [l for l in (tmp_path / "report.md").read_text().splitlines() if l.startswith("- Protocol:")]
    assert len(lines) == 1, lines
    docs = re.findall(r"\b[\w./-]+\.md\b", lines[0])
    assert docs, f"the protocol line names no document: {lines[0]}"
    for doc in docs:
        text = (ROOT / doc).read_text()
        assert "## The protocol" in text, f"{doc} has no protocol section"
