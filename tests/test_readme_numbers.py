"""The README's numbers are the results' (docs/readme_numbers.py): they fail here when they drift."""

from __future__ import annotations

import copy
import json
import re
import tomllib

import pytest

from tests.support import load_script

numbers = load_script("docs/readme_numbers.py")


@pytest.fixture(scope="module")
def results():
    return json.loads(numbers.RESULTS.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def pyproject():
    return tomllib.loads(numbers.PYPROJECT.read_text(encoding="utf-8"))


def _table(results, controller):
    return next(row for row in results["beyond_the_paper"]["table"] if row["controller"] == controller)


def test_the_readme_quotes_the_results():
    readme, generated = numbers.generated()
    assert readme == generated, "README.md's numbers differ from docs/results.json: run python docs/readme_numbers.py"


def test_the_quoted_ratios_are_the_tables(results):
    """The tracking ratios, read back from the README's text, are the table's RMS errors divided."""
    readme = numbers.README.read_text(encoding="utf-8")
    text = " ".join(readme.split())
    eimc, piv, lqr = (_table(results, c)["servo_rms_mm"] for c in ("eimc", "piv", "lqr"))
    found = re.search(r"tracks the servo reference (\d+\.\d) times better than the EIMC and (\d+\.\d) times", text)
    assert found, "the README no longer says how much better the LQR tracks"
    assert float(found[1]) == pytest.approx(eimc / lqr, abs=0.05)
    assert float(found[2]) == pytest.approx(piv / lqr, abs=0.05)


def test_a_changed_result_changes_the_readme(results, pyproject):
    """Drift is caught: results whose LQR tracks twice as badly give another text, and the new ratio."""
    changed = copy.deepcopy(results)
    _table(changed, "lqr")["servo_rms_mm"] *= 2
    before, after = numbers.findings(results), numbers.findings(changed)
    assert before != after
    ratio = _table(results, "eimc")["servo_rms_mm"] / _table(changed, "lqr")["servo_rms_mm"]
    assert f"{ratio:.1f} times better than the EIMC" in " ".join(after.split())


def test_a_controller_added_to_the_table_is_quoted(results):
    more = copy.deepcopy(results)
    row = dict(_table(results, "lqr"), controller="xyz", label="XYZ", servo_rms_mm=0.04321, delay_margin_ms=5.4)
    more["beyond_the_paper"]["table"].append(row)
    text = " ".join(numbers.findings(more).split())
    assert "XYZ tracks it with 0.0432 mm RMS, at a delay margin of 5.4 ms." in text
    assert "XYZ" not in " ".join(numbers.findings(results).split())


def test_the_rail_sentence_quotes_the_step_test(results):
    """The LQR's and any other controller's step-down overshoot are the step test's own numbers."""
    steps = {r["variant"]: r["metrics"] for r in results["specifications"]["scenarios"]["step"]["runs"]}
    text = " ".join(numbers.findings(results).split())
    assert f"overshoot {steps['LQR']['down_overshoot_pct']:.0f} % (its integral held on the rail;" in text
    for row in results["beyond_the_paper"]["table"]:
        if row["controller"] not in ("eimc", "piv", "lqr") and row["label"] in steps:
            assert f"overshoots {steps[row['label']]['down_overshoot_pct']:.0f} % on the step down" in text


def test_verdict_counts_add_up(results):
    text = " ".join(numbers.findings(results).split())
    found = re.search(r"of the paper's (\d+) claims, (\d+) reproduced, (\d+) partly, (\d+) not reproduced", text)
    assert found and int(found[1]) == len(results["claims"]) == sum(int(found[i]) for i in (2, 3, 4))


def test_the_coverage_floor_is_pyprojects(pyproject):
    floor = pyproject["tool"]["coverage"]["report"]["fail_under"]
    assert f"fails below {floor} %" in " ".join(numbers.coverage(pyproject).split())


def test_missing_results_and_blocks_are_named(results, pyproject):
    broken = copy.deepcopy(results)
    del broken["k2"]
    with pytest.raises(numbers.NumbersError, match="k2"):
        numbers.findings(broken)
    broken = copy.deepcopy(results)
    broken["claims"][0]["verdict"] = "maybe"
    with pytest.raises(numbers.NumbersError, match="maybe"):
        numbers.findings(broken)
    texts = numbers.blocks(results, pyproject)
    with pytest.raises(numbers.NumbersError, match="numbers:findings"):
        numbers.render("no blocks here\n", texts)
    twice = "<!-- numbers:findings -->\nx\n<!-- /numbers:findings -->\n" * 2
    with pytest.raises(numbers.NumbersError, match="2 blocks"):
        numbers.render(twice, texts)
