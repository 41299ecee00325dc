"""BENCHMARKS.md's solver section is the committed JSONs: the tables between its
``bench_table.py`` markers are exactly what tools/bench_table.py prints from
docs/results/bench.json (``highmpc bench --json``) and docs/results/bench_vs_previous.json (its
``--compare``). Standard library and pytest only (no highmpc import), so it runs in any
environment."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools/bench_table.py"
BENCH = ROOT / "docs/results/bench.json"
RATIOS = ROOT / "docs/results/bench_vs_previous.json"
BENCHMARKS = ROOT / "BENCHMARKS.md"


def tool(*args):
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True)


def section(begin, end):
    text = BENCHMARKS.read_text()
    assert text.count(begin) == 1 and text.count(end) == 1, f"one {begin} … {end} pair expected"
    return text.split(begin, 1)[1].split(end, 1)[0]


def test_benchmarks_solver_table_is_the_committed_json():
    out = tool(str(BENCH))
    assert out.returncode == 0, out.stderr
    got = section("<!-- bench_table.py: begin -->", "<!-- bench_table.py: end -->")
    assert got.strip() == out.stdout.strip()


def test_benchmarks_ratio_table_is_the_committed_comparison():
    out = tool("--ratios", str(RATIOS))
    assert out.returncode == 0, out.stderr
    got = section("<!-- bench_table.py --ratios: begin -->", "<!-- bench_table.py --ratios: end -->")
    assert got.strip() == out.stdout.strip()


def test_bench_json_records_the_machine():
    m = json.loads(BENCH.read_text())["machine"]
    assert m["cpu_model"] and m["cores"] >= 1 and m["kernels"] in ("avx2+fma", "baseline")


def test_ratios_are_the_medians_of_the_recorded_runs():
    import statistics

    r = json.loads(RATIOS.read_text())
    for row in r["rows"]:
        a, b = row["new_runs"], row["base_runs"]
        assert len(a) == len(b) == r["runs"]
        assert row["new"] == pytest.approx(statistics.median(a))
        assert row["base"] == pytest.approx(statistics.median(b))
        assert row["ratio"] == pytest.approx(statistics.median(x / y for x, y in zip(a, b)))


def test_a_changed_figure_breaks_the_table(tmp_path):
    d = json.loads(BENCH.read_text())
    d["benchmarks"][0]["median_ms"] += 1.0
    edited = tmp_path / "bench.json"
    edited.write_text(json.dumps(d))
    out = tool(str(edited))
    assert out.returncode == 0, out.stderr
    got = section("<!-- bench_table.py: begin -->", "<!-- bench_table.py: end -->")
    assert got.strip() != out.stdout.strip()


def test_a_bench_json_without_the_machine_is_refused(tmp_path):
    d = json.loads(BENCH.read_text())
    del d["machine"]
    edited = tmp_path / "bench.json"
    edited.write_text(json.dumps(d))
    out = tool(str(edited))
    assert out.returncode != 0 and "machine" in out.stderr


def test_readme_search_figures_are_the_committed_bench():
    # README's comparison of the two searches at the fixed start quotes the benchmark's notes:
    # the solves and the traversal time each one found.
    rows = {b["name"]: b["note"] for b in json.loads(BENCH.read_text())["benchmarks"]}
    readme = (ROOT / "README.md").read_text()
    for method, words in (("gradient", "`t_tra* = {t}` from **{n} MPC solves**"),
                          ("wml", "Algorithm 1's {t} from {n} solves")):
        note = rows[f"search, fixed start: {method}"]
        n = note.split(" distinct MPC solves")[0]
        t = note.split("t_tra* = ")[1].split(";")[0]
        assert " ".join(words.format(n=n, t=t).split()) in " ".join(readme.split()), (method, n, t)
