"""docs/results/ is one folder per experiment, each with a README, listed in the index."""
from __future__ import annotations

from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


def test_results_are_folders_with_a_readme_each_listed_in_the_index():
    loose = sorted(p.name for p in RESULTS.iterdir() if p.is_file() and p.name != "README.md")
    assert loose == [], f"files at the root of docs/results/ (put them in an experiment's folder): {loose}"
    index = (RESULTS / "README.md").read_text()
    folders = sorted(p for p in RESULTS.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert len(folders) >= 5
    for d in folders:
        assert (d / "README.md").is_file(), f"docs/results/{d.name}/ has no README.md"
        assert f"`{d.name}/`" in index, f"docs/results/{d.name}/ is not in docs/results/README.md"
