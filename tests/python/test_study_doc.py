"""docs/study_file.md documents every key of the study file, with the reader's own defaults."""
from __future__ import annotations

import runpy
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_study_file_document_holds_the_readers_key_tables():
    doc = (ROOT / "docs" / "study_file.md").read_text()
    generated = doc.split("do not edit by hand -->\n", 1)[1].split("<!-- end of generated", 1)[0]
    tables = runpy.run_path(str(ROOT / "scripts" / "study_file_doc.py"))["key_tables"]()
    assert generated.strip() == tables.strip()
