"""bss.report.documents: the generated blocks of README.md and docs/ are what the committed reports give."""
import re
from pathlib import Path

import pytest

from bss.report import documents

ROOT = Path(__file__).resolve().parents[1]


def test_every_committed_generated_block_equals_what_the_reports_give():
    assert documents.stale(ROOT) == []


def test_the_readme_states_the_measured_and_the_scaled_run_time_and_the_targets():
    text = (ROOT / "README.md").read_text()
    for name in ("timings", "results", "targets"):
        assert f"<!-- begin {name} -->" in text, name


def _project(tmp_path: Path, readme: str) -> Path:
    (tmp_path / "reports").mkdir()
    for name in ("timings.csv", "seeds.csv"):
        (tmp_path / "reports" / name).write_text((ROOT / "reports" / name).read_text())
    (tmp_path / "README.md").write_text(readme)
    return tmp_path


def test_refresh_rewrites_a_block_and_leaves_the_prose(tmp_path):
    root = _project(tmp_path, "# Title\n\nBefore.\n<!-- begin timings -->\nold figure\n<!-- end timings -->\nAfter.\n")
    assert documents.stale(root) == ["README.md: timings"]
    assert documents.refresh(root) == [root / "README.md"]
    text = (root / "README.md").read_text()
    assert "old figure" not in text and "of stage walls on" in text and "against a budget of 2100 s" in text
    assert text.startswith("# Title\n\nBefore.\n<!-- begin timings -->\n") and text.endswith("<!-- end timings -->\nAfter.\n")
    assert documents.stale(root) == [] and documents.refresh(root) == []


def test_an_unknown_block_names_the_file_and_the_valid_blocks(tmp_path):
    root = _project(tmp_path, "<!-- begin timing -->\nx\n<!-- end timing -->\n")
    with pytest.raises(ValueError, match=r"README.md: unknown generated block 'timing'; expected one of"):
        documents.refresh(root)


MANUAL_WORDS = re.compile(r"\b(this round|last round|previous round|round \w+|issue \d+|lent|this machine)\b", re.I)


def test_the_readme_is_a_short_manual_whose_links_resolve():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    assert not MANUAL_WORDS.findall(text), MANUAL_WORDS.findall(text)
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text()):
            if "://" not in target:
                assert (path.parent / target).exists(), f"{path.relative_to(ROOT)} links to {target}, which is missing"


def test_each_doc_begins_by_saying_what_it_is_for():
    for path in sorted((ROOT / "docs").glob("*.md")):
        first = next(line for line in path.read_text().splitlines() if line.strip() and not line.startswith("#"))
        assert len(first) > 40, f"{path.name}: begins with {first!r}"
    assert len((ROOT / "docs" / "training.md").read_text().splitlines()) <= 250
