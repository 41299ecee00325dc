"""Every figure of BENCHMARKS.md is a committed file's: each part between a ``bench_table.py``
marker pair is exactly what tools/bench_table.py prints for that part from the files in
docs/results, and outside the markers and the code blocks no figure with a unit is typed by
hand. Standard library and pytest only (no highmpc import), so it runs in any environment."""

import json
import re
from pathlib import Path

import pytest
from _tables import run_tool

ROOT = Path(__file__).resolve().parents[2]
BENCHMARKS = ROOT / "BENCHMARKS.md"
MARKER = re.compile(r"<!-- ([^>]*?): begin -->(.*?)<!-- \1: end -->", re.S)
# The parts BENCHMARKS.md prints, by the arguments after `bench_table.py` in the marker.
PARTS = ["", "--ratios", "--python", "--algorithm2"]
# A number with a unit of time, a share, a speed-up, a size or a rate (`4 × 4` is a shape, not a
# figure; identifiers such as `x86_64` or `0c2046f` are not numbers).
FIGURE = re.compile(
    r"(?<![\w.])[-+±−]?\d[\d  ,.]*\s?"
    r"(?:ms|µs|us|ns|s|min|h|%|×(?!\s*\d)|GiB|MiB|GB|MB|CPU-s|samples/s|Hz)(?![\w])"
)


def markers(text):
    """{marker name: the text between its begin and end}."""
    found = {}
    for m in MARKER.finditer(text):
        assert m.group(1) not in found, f"two {m.group(1)!r} parts"
        found[m.group(1)] = m.group(2)
    assert text.count(": begin -->") == text.count(": end -->") == len(found), "an unpaired marker"
    return found


def typed_figures(text):
    """The figures with a unit outside the markers, the fenced code blocks and HTML comments."""
    text = MARKER.sub("", text)
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    return [m.group().strip() for m in FIGURE.finditer(text)]


def test_benchmarks_prints_exactly_the_known_parts():
    names = markers(BENCHMARKS.read_text())
    assert sorted(names) == sorted(f"bench_table.py {p}".strip() for p in PARTS)


@pytest.mark.parametrize("part", PARTS)
def test_every_part_is_what_the_tool_prints_from_the_committed_files(part):
    out = run_tool("bench_table.py", *part.split())
    assert out.returncode == 0, out.stderr
    got = markers(BENCHMARKS.read_text())[f"bench_table.py {part}".strip()]
    assert got.strip() == out.stdout.strip()


def test_no_figure_is_typed_outside_the_markers():
    assert typed_figures(BENCHMARKS.read_text()) == []


@pytest.mark.parametrize(
    "prose",
    [
        "three runs in a row: 1.51, 1.54 and 2.34 ms.",
        "the kernel went from 0.79 → 0.58 µs per interval",
        "the sweep 3–6 % faster",
        "the wheel builds in 47 s",
        "a speed-up of 1.8× on two cores",
        "548 CPU-s on a loaded host",
    ],
)
def test_the_figure_check_sees_typed_figures(prose):
    assert typed_figures(f"Some prose.\n\n{prose}\n") != []


@pytest.mark.parametrize(
    "prose",
    [
        "KKT tolerance 1e-6, `--cold-repeats 50`, N = 30 and 15 iterations",
        "`git show 0c2046f:BENCHMARKS.md`, linux x86_64, the 2-D Algorithm 1",
        "nalgebra's 4 × 4 products, (2) 2 threads against 1",
        "```\nhighmpc bench  # 1.5 ms\n```",
        "<!-- bench_table.py --x: begin -->\n| 1.5 ms |\n<!-- bench_table.py --x: end -->",
    ],
)
def test_the_figure_check_leaves_settings_names_code_and_tables_alone(prose):
    assert typed_figures(f"Some prose.\n\n{prose}\n") == []


def edited(tmp_path, path, edit):
    d = json.loads(path.read_text())
    edit(d)
    p = tmp_path / path.name
    p.write_text(json.dumps(d))
    return p


PYTHON = ROOT / "docs/results/python_bench.json"
REPRODUCE = ROOT / "docs/results/reproduce.json"
GRADIENT = ROOT / "docs/results/reproduce_gradient.json"


def slower_python_solve(d):
    """The Python solve 20 % slower, every figure of the file still consistent."""
    f = d["figures"]
    d["round_figures"]["solve_python_median_ms"] = [1.2 * x for x in d["round_figures"]["solve_python_median_ms"]]
    f["solve_python_median_ms"] = min(d["round_figures"]["solve_python_median_ms"])
    f["solve_ratio"] = f["solve_python_median_ms"] / f["solve_cli_median_ms"]


@pytest.mark.parametrize(
    "part, path, edit",
    [
        ("--python", PYTHON, slower_python_solve),
        ("--python", PYTHON, lambda d: d["machine"].__setitem__("cores", 64)),
        ("--algorithm2", REPRODUCE, lambda d: d["timings_s"].__setitem__("total_s", d["timings_s"]["total_s"] + 60)),
        ("--algorithm2", REPRODUCE, lambda d: d["collection"]["timing"].__setitem__("samples_per_s", 1.0)),
        ("--algorithm2", REPRODUCE, lambda d: d["evaluation"]["controllers"][0]["step_ms"].__setitem__("median", 9.0)),
    ],
)
def test_a_changed_figure_breaks_its_part(tmp_path, part, path, edit):
    p = edited(tmp_path, path, edit)
    files = [str(p)] if part != "--algorithm2" else [str(p), str(GRADIENT)]
    out = run_tool("bench_table.py", part, *files)
    assert out.returncode == 0, out.stderr
    assert markers(BENCHMARKS.read_text())[f"bench_table.py {part}"].strip() != out.stdout.strip()


@pytest.mark.parametrize(
    "path, edit, message",
    [
        (PYTHON, lambda d: d.pop("machine"), "missing field(s) machine"),
        (PYTHON, lambda d: d["round_figures"]["solve_python_median_ms"].pop(), "rounds, not"),
        (PYTHON, lambda d: d["figures"].__setitem__("solve_python_median_ms", 99.0), "is not its rounds'"),
        (PYTHON, lambda d: d["figures"].__setitem__("solve_ratio", 0.5), "solve_ratio is not"),
        (PYTHON, lambda d: d["figures"].__setitem__("batch256_speedup_2t_vs_1t", 3.0), "speedup_2t_vs_1t is not"),
        (REPRODUCE, lambda d: d["timings_s"].pop("train_s"), "timings_s: missing field(s) train_s"),
        (REPRODUCE, lambda d: d["evaluation"]["controllers"][1]["failed_episodes"].append(10**6), "pass_rate"),
    ],
)
def test_the_new_parts_refuse_an_incomplete_or_inconsistent_file(tmp_path, path, edit, message):
    p = edited(tmp_path, path, edit)
    part = "--python" if path == PYTHON else "--algorithm2"
    out = run_tool("bench_table.py", part, str(p))
    assert out.returncode != 0 and out.stdout == ""
    assert message in out.stderr, out.stderr


def test_python_bench_records_the_machine_as_bench_json_does():
    py = json.loads(PYTHON.read_text())["machine"]
    solver = json.loads((ROOT / "docs/results/bench.json").read_text())["machine"]
    assert sorted(py) == sorted(solver)
    assert py["cpu_model"] and py["cores"] >= 1 and py["kernels"] in ("avx2+fma", "baseline")


def test_the_reproductions_are_the_two_teachers_at_full_scale():
    runs = [json.loads(p.read_text()) for p in (REPRODUCE, GRADIENT)]
    assert [r["collection"]["settings"]["teacher"]["method"] for r in runs] == ["wml", "gradient"]
    assert not any(r["quick"] for r in runs)
