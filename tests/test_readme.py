"""The README is for users: short, and every number in its tables comes from a results file."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def test_every_readme_table_row_is_a_row_of_the_full_results():
    results = (REPO / "docs" / "results_full.md").read_text().splitlines()
    rows = [ln for ln in README.splitlines()
            if ln.startswith("| ") and any(c.isdigit() for c in ln) and "---" not in ln]
    numeric = [r for r in rows
               if any(c.strip().replace(".", "").isdigit() for c in r.split("|")[2:])]
    assert len(numeric) >= 16
    missing = [r for r in numeric if r not in results]
    assert not missing, f"README rows not in docs/results_full.md: {missing}"


def test_readme_stays_short_and_links_only_to_files_that_exist():
    assert len(README.encode()) <= 9000
    import re

    for target in re.findall(r"\]\(([^)#:]+)\)", README):
        assert (REPO / target).exists(), target


def test_committed_tables_are_rendered_from_the_committed_results_json():
    """docs/results_<mode>.md holds exactly what the JSON beside it renders to, so any number
    in the docs can be checked by a program (docs/results/<mode>/, written by reproduce)."""
    import json

    from real_mini.data.taxonomy import get_split
    from real_mini.experiments.incremental import il_markdown
    from real_mini.experiments.open_world import open_world_markdown
    from real_mini.experiments.oseg_tables import oseg_markdown

    checked = 0
    for mode in ("quick", "full"):
        folder = REPO / "docs" / "results" / mode
        if mode == "full" and not folder.is_dir():
            continue  # the full protocol's JSON lands with its next run
        tables = (REPO / "docs" / f"results_{mode}.md").read_text()
        for path in sorted(folder.glob("*.json")):
            result = json.loads(path.read_text())
            split = get_split(result["world"])
            kind = path.name.split("_")[0]
            md = {"oseg": lambda r: oseg_markdown(r),
                  "il": lambda r, s=split: il_markdown(r, s),
                  "open": lambda r, s=split: open_world_markdown(r, s)}[kind](result)
            assert md.strip() in tables, f"{path.name} does not render to a part of " \
                                         f"results_{mode}.md"
            checked += 1
    assert checked >= 5  # Tab. 1 and IL of both worlds, and the loop


def test_committed_benchmark_tables_are_rendered_from_their_json():
    """benchmarks/results/**/bench.md holds the rows its bench.json renders to (the JSON
    keeps its keys sorted, so the rows are compared as a set of lines)."""
    import json

    from real_mini.bench.report import markdown

    folders = sorted(p.parent for p in (REPO / "benchmarks" / "results").rglob("bench.json"))
    assert folders
    for folder in folders:
        rendered = markdown(json.loads((folder / "bench.json").read_text()))
        assert sorted(rendered.splitlines()) == sorted((folder / "bench.md").read_text()
                                                       .splitlines()), folder


def test_a_failed_active_policy_measurement_is_a_row_that_says_so():
    import json

    from real_mini.bench.report import markdown

    r = json.loads((REPO / "benchmarks" / "results" / "model" / "bench.json").read_text())
    run = next(b for b in r["model"].values() if "inference_active_ms" in b)
    run["inference_active_ms"] = {"error": "inference ... failed (exit 1): boom"}
    row = next(line for line in markdown(r).splitlines() if "OMP_WAIT_POLICY=ACTIVE" in line)
    assert "not measured" in row and "boom" in row


def test_publish_results_replaces_one_world_s_sections_only():
    """scripts/publish_results.py re-renders the contiguous ``### ... <world> world`` block of
    a results file; the other world's sections and the time table stay as they are."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "publish_results", REPO / "scripts" / "publish_results.py")
    publish = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(publish)
    for mode in ("quick", "full"):
        lines = (REPO / "docs" / f"results_{mode}.md").read_text().splitlines()
        k0, k1 = publish.world_sections("\n".join(lines), "kitti")
        n0, n1 = publish.world_sections("\n".join(lines), "nuscenes")
        assert k0 < k1 == n0 < n1  # the nuScenes block starts where the KITTI one ends
        assert all("nuscenes world" not in line for line in lines[k0:k1] if line[:4] == "### ")
        assert lines[n1].startswith("### Time per stage")
