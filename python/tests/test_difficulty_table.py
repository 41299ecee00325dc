"""README's difficulty map (section "Where does the decision matter?") is the committed JSON:
the part between the markers is exactly what tools/difficulty_table.py prints from
docs/results/difficulty.json, and the tool refuses a JSON whose numbers disagree with each
other. Standard library and pytest only (no highmpc import), so it runs in any environment."""

import copy
import json
from pathlib import Path

import pytest
from _tables import readme_is_printed, run_tool

ROOT = Path(__file__).resolve().parents[2]
JSON = ROOT / "docs/results/difficulty.json"


def tool(*args):
    return run_tool("difficulty_table.py", *args)


def test_readme_difficulty_section_is_the_committed_json():
    readme_is_printed("difficulty_table.py", str(JSON))


def test_readme_close_gate_section_is_its_committed_json():
    readme_is_printed("difficulty_table.py", str(ROOT / "docs/results/difficulty_close_gate.json"), marker="close_gate")


def test_readme_mg2_section_is_its_committed_json():
    out = readme_is_printed("difficulty_table.py", str(ROOT / "docs/results/difficulty_mg2.json"), marker="mg2")
    assert "Track `mg2`" in out.stdout


def test_readme_thrust12_sections_are_their_committed_json():
    """The α study: the same 100 starts with α fixed and with α decided online."""
    fixed, decided = (ROOT / f"docs/results/difficulty_thrust12{s}.json" for s in ("", "_alpha"))
    readme_is_printed("difficulty_table.py", str(fixed), marker="thrust12")
    out = readme_is_printed("difficulty_table.py", str(decided), marker="thrust12_alpha")
    assert "deciding the weight spread α" in out.stdout
    a, b = (json.loads(p.read_text()) for p in (fixed, decided))
    assert not a["high_search"].get("search_alpha") and b["high_search"]["search_alpha"]
    assert (a["seed"], a["episodes"]) == (b["seed"], b["episodes"]) == (5151, 100)
    # The same task: the thrust-limited configuration, apart from the teacher's switch.
    for d in (a, b):
        assert "input_upper = [12.0, 6.0, 6.0, 6.0]" in d["config"]


def test_every_cell_flew_every_controller_from_the_same_number_of_starts():
    d = json.loads(JSON.read_text())
    cells = [d["nominal"]] + [p["cell"] for a in d["axes"] for p in a["points"]]
    for cell in cells:
        names = [c["name"] for c in cell["controllers"]]
        assert names == d["controllers"]
        assert {c["episodes"] for c in cell["controllers"]} == {d["episodes"]}
        tuned = [c for c in cell["controllers"] if c["name"] == "heuristic:tuned"]
        assert len(tuned) == 1 and tuned[0]["tuned_speed"] == tuned[0]["tuning"]["speed"]
        assert tuned[0]["tuning"]["stream"] == d["tuning_stream"] != d["evaluation_stream"]
    # Each axis holds the nominal cell once, by increasing x.
    for a in d["axes"]:
        xs = [p["x"] for p in a["points"]]
        assert xs == sorted(xs) and sum(p["nominal"] for p in a["points"]) == 1


def broken(tmp_path, edit):
    d = copy.deepcopy(json.loads(JSON.read_text()))
    edit(d)
    p = tmp_path / "difficulty.json"
    p.write_text(json.dumps(d))
    return tool(str(p))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("seed"), "missing field(s) seed"),
        (lambda d: d["nominal"]["controllers"][0].pop("pass_rate_ci95"), "nominal.controllers[0]: missing field(s) pass_rate_ci95"),
        (lambda d: d["axes"][0]["points"][0]["cell"]["controllers"][0]["miss_m"].pop("median"), "axes[0].points[0].cell.controllers[0].miss_m: missing field(s) median"),
        (lambda d: d["nominal"]["controllers"].pop(1), "nominal: no controller(s)"),
        (lambda d: d["nominal"]["controllers"][0]["failed_episodes"].append(10**6), "disagree"),
        (lambda d: d["nominal"]["margins"][0]["paired"].__setitem__("only_first_passed", 99), "nominal.margins[0].paired: disagrees"),
        (lambda d: d["nominal"]["margins"][0].__setitem__("points", 55.0), "nominal.margins[0]: points"),
        (lambda d: d["decisive_cells"].append("made up"), "decisive_cells"),
    ],
)
def test_the_tool_names_what_is_missing_or_inconsistent(tmp_path, edit, message):
    out = broken(tmp_path, edit)
    assert out.returncode != 0 and out.stdout == ""
    assert message in out.stderr, out.stderr


def test_readme_close_gate_evaluation_is_its_committed_json():
    readme_is_printed("eval_table.py", str(ROOT / "docs/results/close_gate_eval.json"), marker="close_gate")
    d = json.loads((ROOT / "docs/results/close_gate_eval.json").read_text())
    # A seed the selection run (difficulty_close_gate.json) did not use, 500 starts each.
    selection = json.loads((ROOT / "docs/results/difficulty_close_gate.json").read_text())
    assert d["eval"]["seed"] != selection["seed"]
    assert {c["episodes"] for c in d["eval"]["controllers"]} == {500}
