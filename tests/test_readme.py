"""The README is for users: short, and every number in its tables comes from a results file."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def test_every_readme_table_row_is_a_row_of_the_full_results():
    results = (REPO / "docs" / "results_full.md").read_text().splitlines()
    rows = [ln for ln in README.splitlines()
            if ln.startswith("| ") and any(c.isdigit() for c in ln) and "---" not in ln]
    numeric = [r for r in rows if r.split("|")[2].strip().replace(".", "").isdigit()]
    assert len(numeric) >= 16
    missing = [r for r in numeric if r not in results]
    assert not missing, f"README rows not in docs/results_full.md: {missing}"


def test_readme_stays_short_and_links_only_to_files_that_exist():
    assert len(README.encode()) <= 9000
    import re

    for target in re.findall(r"\]\(([^)#:]+)\)", README):
        assert (REPO / target).exists(), target
