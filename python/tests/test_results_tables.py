"""README's results tables are the committed JSONs: the section "Is the learned decision worth
it?" is exactly what tools/tuned_rule.py prints from docs/results/tuned_rule.json. Standard
library and pytest only (no highmpc import), so it runs in any environment."""

import copy
import json
from pathlib import Path

import pytest
from _tables import readme_is_printed, run_tool

ROOT = Path(__file__).resolve().parents[2]
JSON = ROOT / "docs/results/tuned_rule.json"


def tool(*args):
    return run_tool("tuned_rule.py", *args)


def test_readme_tuned_rule_section_is_the_committed_json():
    readme_is_printed("tuned_rule.py", str(JSON))


def test_every_world_flew_every_controller_from_the_same_seed():
    d = json.loads(JSON.read_text())
    worlds = [r["world"] for r in d["runs"]]
    known = ["nominal", "delay", "thrust", "wind", "gate_length"]
    assert worlds[0] == "nominal" and worlds == [w for w in known if w in worlds]
    for r in d["runs"]:
        assert r["eval"]["seed"] == d["seed"] and f"--seed {d['seed']}" in r["command"]
        for c in d["controllers"]:
            assert f"--controller {c}" in r["command"]
        tuned = [c for c in r["eval"]["controllers"] if c["name"] == "heuristic:tuned"]
        assert len(tuned) == 1 and tuned[0]["tuned_speed"] == tuned[0]["tuning"]["speed"]


def broken(tmp_path, edit):
    d = json.loads(JSON.read_text())
    d = copy.deepcopy(d)
    edit(d)
    p = tmp_path / "tuned_rule.json"
    p.write_text(json.dumps(d))
    return tool(str(p))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("seed"), "missing field(s) seed"),
        (lambda d: d["policy"].pop("sha256"), "policy: missing field(s) sha256"),
        (lambda d: d["runs"][1]["eval"]["controllers"][0].pop("pass_rate_ci95"), "runs[1].eval.controllers[0]: missing field(s) pass_rate_ci95"),
        (lambda d: d["runs"][1]["eval"]["controllers"][-1].pop("tuned_speed"), "runs[1].eval.controllers[5]: missing field(s) tuned_speed"),
        (lambda d: d["runs"][0]["eval"]["controllers"][0]["miss_m"].pop("p95"), "runs[0].eval.controllers[0].miss_m: missing field(s) p95"),
        (lambda d: d["runs"][1]["eval"]["controllers"].pop(1), "runs[1].eval: no controller(s) standard"),
        (lambda d: d["runs"][0]["eval"].__setitem__("seed", -1), "runs[0].eval: seed -1"),
        (lambda d: d["runs"][0]["eval"]["controllers"][0]["failed_episodes"].append(10**6), "pass_rate"),
    ],
)
def test_the_loader_names_what_is_missing_or_inconsistent(tmp_path, edit, message):
    out = broken(tmp_path, edit)
    assert out.returncode != 0 and out.stdout == ""
    assert message in out.stderr, out.stderr


def test_the_paired_comparison_is_recomputed_when_the_pair_is_absent(tmp_path):
    def drop(d):
        for r in d["runs"]:
            r["eval"]["paired"] = []

    out = broken(tmp_path, drop)
    assert out.returncode == 0, out.stderr
    assert out.stdout == tool(str(JSON)).stdout


def test_readme_estimation_table_is_the_committed_json():
    readme_is_printed("estimation_table.py", str(ROOT / "docs/results/estimation.json"))
    d = json.loads((ROOT / "docs/results/estimation.json").read_text())
    for w in d["worlds"]:
        # The two columns of a world fly the same starts in the same world.
        off, on = w["off"]["eval"], w["on"]["eval"]
        assert (off["seed"], off["episodes"], off["perturbation"]) == (on["seed"], on["episodes"], on["perturbation"])
        assert not any(off["estimation"][k] for k in ("gate", "disturbance", "compensate_delay"))
        assert any(on["estimation"][k] for k in ("gate", "disturbance", "compensate_delay"))


TRACK_JSON = ROOT / "docs/results/reproduce_mg2_gradient.json"


def test_readme_track_table_is_the_committed_results_json():
    readme_is_printed("track_table.py", str(TRACK_JSON))
    d = json.loads(TRACK_JSON.read_text())
    # Every controller flew the same starts: the paired counts agree with the pass counts.
    by_name = {c["name"]: c for c in d["evaluation"]}
    for p in d["paired"]:
        a, b = by_name[p["first"]], by_name[p["second"]]
        assert a["episodes"] == b["episodes"] == p["episodes"]
        both_failed = len(set(a["failed_episodes"]) & set(b["failed_episodes"]))
        assert a["all_gates_passed"] - b["all_gates_passed"] == p["only_first_passed"] - p["only_second_passed"]
        assert len(a["failed_episodes"]) - both_failed == p["only_second_passed"]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("teacher"), "missing field(s) teacher"),
        (lambda d: d["evaluation"][1].pop("pass_rate_ci95"), "evaluation[1]: missing field(s) pass_rate_ci95"),
        (lambda d: d["evaluation"][0].__setitem__("all_gates_passed", 3), "evaluation[0]: pass_rate"),
        (lambda d: d["evaluation"][0]["gates"][1].__setitem__("pass_rate", 0.1), "gate 1 passed less often"),
    ],
)
def test_the_track_table_names_what_is_missing_or_inconsistent(tmp_path, edit, message):
    refused_by_name(tmp_path, "track_table.py", TRACK_JSON, edit, message)


def refused_by_name(tmp_path, script, committed, edit, message, *args):
    """``script`` (with ``args``) refuses the committed JSON after ``edit``: no output,
    ``message`` on stderr."""
    d = json.loads(committed.read_text())
    edit(d)
    p = tmp_path / "results.json"
    p.write_text(json.dumps(d))
    out = run_tool(script, str(p), *args)
    assert out.returncode != 0 and out.stdout == ""
    assert message in out.stderr, out.stderr


REPRODUCE_JSON = ROOT / "docs/results/reproduce.json"
GRADIENT_JSON = ROOT / "docs/results/reproduce_gradient.json"


@pytest.mark.parametrize("part", ["algorithm1", "algorithm2"])
def test_readme_reproduction_tables_are_the_committed_results_json(part):
    readme_is_printed("reproduce_table.py", str(REPRODUCE_JSON), "--part", part, marker=part)


def test_readme_gradient_teacher_paragraph_is_the_committed_results_json():
    out = readme_is_printed("reproduce_table.py", str(GRADIENT_JSON), "--part", "gradient-teacher",
                            marker="gradient-teacher")
    d = json.loads(GRADIENT_JSON.read_text())
    assert not d["quick"] and d["collection"]["settings"]["teacher"]["method"] == "gradient"
    assert f"{d['collection']['solver']['search_solves'] / d['collection']['samples_shard']:.1f} search solves" in out.stdout


def test_the_gradient_teacher_paragraph_refuses_an_algorithm1_run(tmp_path):
    refused_by_name(tmp_path, "reproduce_table.py", REPRODUCE_JSON, lambda d: None,
                    "expected 'gradient'", "--part", "gradient-teacher")


def test_the_reproduction_is_full_scale_and_its_controllers_flew_the_same_starts():
    d = json.loads(REPRODUCE_JSON.read_text())
    assert not d["quick"]
    main = [c for c in d["evaluation"]["controllers"] if c["name"] != "high-search"]
    assert len({c["episodes"] for c in main}) == 1
    names = {c["name"] for c in main}
    for p in d["evaluation"]["paired"]:
        assert p["first"] in names and p["second"] in names and p["episodes"] == main[0]["episodes"]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d["algorithm1"].pop("t_tra"), "algorithm1: missing field(s) t_tra"),
        (lambda d: d["evaluation"]["controllers"][0]["failed_episodes"].append(10**6), "pass_rate"),
        (lambda d: d["training"].pop("test_rmse_s"), "training: missing field(s) test_rmse_s"),
    ],
)
def test_the_reproduction_table_names_what_is_missing_or_inconsistent(tmp_path, edit, message):
    refused_by_name(tmp_path, "reproduce_table.py", REPRODUCE_JSON, edit, message)
