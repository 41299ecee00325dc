"""docs/domain_randomisation.md's tables are the committed JSON: the part between the markers is
exactly what tools/domain_randomisation.py prints from docs/results/domain_randomisation.json,
and the tool refuses a JSON whose numbers disagree with each other. Standard library and pytest
only (no highmpc import), so it runs in any environment."""

import copy
import json
from pathlib import Path

import pytest
from _tables import run_tool, section

ROOT = Path(__file__).resolve().parents[2]
JSON = ROOT / "docs/results/domain_randomisation.json"
DOC = "docs/domain_randomisation.md"
BEGIN, END = "<!-- domain_randomisation.py: begin -->", "<!-- domain_randomisation.py: end -->"


def tool(*args):
    return run_tool("domain_randomisation.py", *args)


def test_the_document_table_is_what_the_tool_prints_from_the_committed_json():
    out = tool(str(JSON))
    assert out.returncode == 0, out.stderr
    printed = out.stdout.strip()
    assert printed.startswith(BEGIN) and printed.endswith(END)
    inner = printed[len(BEGIN):-len(END)]
    assert section(DOC, BEGIN, END).strip() == inner.strip()


def test_the_study_compares_like_with_like():
    d = json.loads(JSON.read_text())
    st = d["steps"]
    # The same collection seed and size, one of them randomised over the ranges named.
    mn, mr = st["collect-nominal"]["manifest"], st["collect-randomised"]["manifest"]
    assert mn["seed"] == mr["seed"] == d["collect_seed"]
    assert mn["samples_shard"] == mr["samples_shard"] == d["samples"]
    assert "randomize" not in mn["data_settings"] and "worlds" not in mn
    ranges = {r["key"]: (r["lo"], r["hi"]) for r in mr["data_settings"]["randomize"]}
    assert ranges == {r.split("=")[0]: tuple(map(float, r.split("=")[1].split(":"))) for r in d["randomize"]}
    assert len(mr["worlds"]) == mr["episodes_shard"]
    for w in mr["worlds"]:
        assert all(ranges[k][0] <= v <= ranges[k][1] for k, v in w.items())
    # The ranges cover every level the sweep flies on these axes.
    for p in st["robustness-nominal"]["robustness"]["perturbations"]:
        lo, hi = ranges[p["key"]]
        assert all(lo <= level["level"] <= hi for level in p["levels"])
    # The same training settings; the same seeds and starts for both policies.
    assert st["train-nominal"]["training"]["settings"] == st["train-randomised"]["training"]["settings"]
    rn, rr = st["robustness-nominal"]["robustness"], st["robustness-randomised"]["robustness"]
    assert rn["seed"] == rr["seed"] == d["eval_seed"]
    assert rn["controllers"] == ["high-mlp", "heuristic:tuned", "standard"] and rr["controllers"] == ["high-mlp"]
    en, er = st["eval-nominal"]["eval"], st["eval-randomised"]["eval"]
    assert en["seed"] == er["seed"] == d["eval_seed"] and en["episodes"] == er["episodes"] == 500
    # Both commands fly the policies they are said to.
    for p in ("nominal", "randomised"):
        for k in ("robustness", "eval"):
            assert f"--policy OUTDIR/policy-{p}.safetensors" in st[f"{k}-{p}"]["command"]


def broken(tmp_path, edit):
    d = copy.deepcopy(json.loads(JSON.read_text()))
    edit(d)
    p = tmp_path / "domain_randomisation.json"
    p.write_text(json.dumps(d))
    return tool(str(p))


def first_level(d, run="nominal"):
    return d["steps"][f"robustness-{run}"]["robustness"]["perturbations"][0]["levels"][1]["controllers"][0]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("eval_seed"), "top: missing field(s) eval_seed"),
        (lambda d: d["steps"].pop("eval-randomised"), "steps: missing step eval-randomised"),
        (lambda d: first_level(d).__setitem__("pass_rate", 0.123), "disagrees with"),
        (lambda d: first_level(d, "randomised")["failed_episodes"].append(10**6), "disagrees with"),
        (lambda d: first_level(d).__setitem__("pass_rate_ci95", [0.0, 1.0]), "is not the Wilson interval"),
        (lambda d: d["steps"]["robustness-randomised"]["robustness"].__setitem__("seed", 1), "robustness-randomised.robustness: seed 1"),
        (lambda d: d["steps"]["eval-randomised"]["eval"].__setitem__("seed", 1), "eval-randomised.eval: seed 1"),
        (lambda d: d["steps"]["eval-nominal"]["eval"]["controllers"].pop(), "eval-nominal.eval: no controller(s)"),
        (lambda d: d["steps"]["robustness-randomised"]["robustness"]["perturbations"][0]["levels"].pop(), "levels differ"),
    ],
)
def test_the_tool_names_what_is_missing_or_inconsistent(tmp_path, edit, message):
    out = broken(tmp_path, edit)
    assert out.returncode != 0 and out.stdout == ""
    assert message in out.stderr, out.stderr
