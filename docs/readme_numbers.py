"""The README's numbers, generated from ``docs/results.json`` and ``pyproject.toml``.

Each block of the README between ``<!-- numbers:NAME -->`` and ``<!-- /numbers:NAME -->`` is the
text :func:`blocks` renders for NAME, every number in it read from the results (``maglev report
--out docs --force`` writes them) or from the coverage floor in ``[tool.coverage.report]``:

    python docs/readme_numbers.py           # rewrite the README's blocks
    python docs/readme_numbers.py --check   # exit 1 when they differ from the results

``tests/test_readme_numbers.py`` fails when the README and the results drift apart.  A number
typed by hand anywhere else in the README is a number that will go stale: put it in a block.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import textwrap
import tomllib
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results.json"
PYPROJECT = ROOT / "pyproject.toml"
WIDTH = 96  # the README's prose is wrapped near this
BLOCK = re.compile(r"(<!-- numbers:(?P<name>[a-z-]+) -->\n)(?P<body>.*?)(<!-- /numbers:(?P=name) -->)", re.DOTALL)
VERDICTS = ("reproduced", "partly", "not reproduced")


class NumbersError(ValueError):
    """The results lack what a block quotes, or the README lacks a block."""


def _row(table: list[Mapping[str, Any]], controller: str) -> Mapping[str, Any]:
    for row in table:
        if row.get("controller") == controller:
            return row
    raise NumbersError(f"docs/results.json: beyond_the_paper.table has no row for {controller!r}")


def _counts(claims: list[Mapping[str, Any]]) -> str:
    counts = Counter(claim["verdict"] for claim in claims)
    unknown = sorted(set(counts) - set(VERDICTS))
    if unknown:
        raise NumbersError(f"docs/results.json: verdicts {unknown} are none of {', '.join(VERDICTS)}")
    return ", ".join(f"{counts[v]} {v}" for v in VERDICTS)


def _others(table: list[Mapping[str, Any]], steps: Mapping[str, Mapping[str, Any]]) -> str:
    """A sentence for each controller of the table beyond the paper's two and the LQR (its step
    down's overshoot where the step test ran it)."""
    return "".join(
        f"{row['label']} tracks it with {row['servo_rms_mm']:.4f} mm RMS, at a delay margin of "
        f"{row['delay_margin_ms']:.1f} ms"
        + (
            f", and overshoots {steps[row['label']]['down_overshoot_pct']:.0f} % on the step down"
            if row["label"] in steps
            else ""
        )
        + ".  "
        for row in table
        if row.get("controller") not in ("eimc", "piv", "lqr")
    )


def _rail(steps: Mapping[str, Mapping[str, Any]]) -> str:
    """The LQR's step down, where the amplifier's −24 V rail binds (when the step test ran it)."""
    if "LQR" not in steps:
        return ""
    return (
        f"On the step down the ±24 V rail makes it overshoot {steps['LQR']['down_overshoot_pct']:.0f} % "
        "(its integral held on the rail; `controller.rail_aware_filter=true` takes it to a few per cent at "
        "a cost on the regulatory peak: docs/controllers.md).  "
    )


def findings(results: Mapping[str, Any]) -> str:
    """The "What the twin finds" summary, its numbers from the results."""
    try:
        table = results["beyond_the_paper"]["table"]
        eimc, piv, lqr = (_row(table, name) for name in ("eimc", "piv", "lqr"))
        servo = next(c for c in results["claims"] if c["section"] == "6.1")
        adc_mm = next(t["value"] for t in servo["tolerances"] if t["unit"] == "mm")
        k2 = results["k2"]
        specs = results["specifications"]
        steps = {r["variant"]: r["metrics"] for r in specs["scenarios"]["step"]["runs"]}
        step_piv = steps["PIV"]
        piv_linear = specs["piv_linear"]["discrete_linear"]["overshoot_pct"]
        current = specs["current_loop_linear"]["discrete_linear"]["overshoot_pct"]
        prediction_mm = results["servo_prediction_mm"]
        claims, spec_claims = results["claims"], specs["claims"]
    except (KeyError, StopIteration, TypeError) as error:
        raise NumbersError(f"docs/results.json lacks what the README quotes: {error!r}") from None
    text = (
        "In short: the EIMC holds the ball and rejects disturbances, but with λ = 0.2 s its servo "
        "response is the first-order lag eq. (14) predicts, so it tracks eq. (37) with a "
        f"{eimc['servo_p2p_mm']:.2f} mm peak-to-peak error (the linearised loop predicts "
        f"{prediction_mm:.2f} mm), not 0.004 mm ({100 * 0.004 / adc_mm:.0f} % of one ADC count, "
        f"{1e3 * adc_mm:.1f} µm); PIV tracks better at low frequency; no controller survives a 30 ms "
        "delay on a plant whose unstable time constant is 17.5 ms (the delay margins are "
        f"{eimc['delay_margin_ms']:.1f} ms for the EIMC and {piv['delay_margin_ms']:.1f} ms for PIV); "
        "conventional IMC loses the ball at the rate of the ball's unstable pole; and K2's tuning rule "
        "does not solve the H∞ problem of eq. (17): the numerical optimum lowers its cost from "
        f"{k2['rule']['hinf_cost']:.2f} to {k2['optimum']['hinf_cost']:.2f}, at a delay margin of "
        f"{k2['optimum']['delay_margin_ms']:.1f} ms against the rule's {k2['rule']['delay_margin_ms']:.1f} ms.  "
        "Quanser's PIV, designed for 5 % overshoot, overshoots "
        f"{step_piv['up_overshoot_pct']:.0f} % (up) and {step_piv['down_overshoot_pct']:.0f} % (down) "
        f"on the twin, as its linearised loop predicts ({piv_linear:.0f} %: the design places the poles "
        f"and not the zeros), and its current loop's 1.5 % becomes {current:.0f} %.  The LQR beyond the "
        f"paper tracks the servo reference {eimc['servo_rms_mm'] / lqr['servo_rms_mm']:.1f} times better "
        f"than the EIMC and {piv['servo_rms_mm'] / lqr['servo_rms_mm']:.1f} times better than PIV "
        f"({lqr['servo_rms_mm']:.4f} mm RMS against {eimc['servo_rms_mm']:.4f} mm and "
        f"{piv['servo_rms_mm']:.4f} mm), with a smaller delay margin ({lqr['delay_margin_ms']:.1f} ms).  "
        f"{_rail(steps)}{_others(table, steps)}"
        f"The verdicts: of the paper's {len(claims)} claims, {_counts(claims)}; of Quanser's "
        f"{len(spec_claims)} design specifications, {_counts(spec_claims)}."
    )
    return textwrap.fill(text, WIDTH, break_on_hyphens=False, break_long_words=False)


def coverage(pyproject: Mapping[str, Any]) -> str:
    """The coverage sentence: the floor CI enforces (a measured figure goes stale with every commit)."""
    try:
        floor = pyproject["tool"]["coverage"]["report"]["fail_under"]
        sources = pyproject["tool"]["coverage"]["run"]["source"]
    except KeyError as error:
        raise NumbersError(f"pyproject.toml lacks the coverage setting {error}") from None
    names = [f"`{s}`" for s in sources]
    text = (
        f"CI measures the coverage of the lines of {', '.join(names[:-1])} and {names[-1]} on a fresh clone, "
        f"command-line subprocesses included, and fails below {floor} % (`[tool.coverage.report]`); "
        "`.ci/run` prints the figure."
    )
    return textwrap.fill(text, WIDTH, break_on_hyphens=False, break_long_words=False)


def blocks(results: Mapping[str, Any], pyproject: Mapping[str, Any]) -> dict[str, str]:
    """Block name → its text."""
    return {"findings": findings(results), "coverage": coverage(pyproject)}


def render(readme: str, texts: Mapping[str, str]) -> str:
    """``readme`` with each block's body replaced by its text; every block must be there once."""
    found = Counter(m["name"] for m in BLOCK.finditer(readme))
    for name in texts:
        if found[name] != 1:
            raise NumbersError(f"README.md: {found[name]} blocks <!-- numbers:{name} -->; there must be one")
    unknown = sorted(set(found) - set(texts))
    if unknown:
        raise NumbersError(f"README.md: blocks {unknown} have no generator; the generated ones: {', '.join(texts)}")
    return BLOCK.sub(lambda m: f"{m[1]}{texts[m['name']]}\n{m[4]}", readme)


def generated(readme_path: Path = README) -> tuple[str, str]:
    """The README as it is and as the results make it."""
    readme = readme_path.read_text(encoding="utf-8")
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    pyproject = tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))
    return readme, render(readme, blocks(results, pyproject))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python docs/readme_numbers.py", description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when the README's numbers differ from the results")
    args = parser.parse_args(argv)
    try:
        readme, new = generated()
    except NumbersError as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    if new == readme:
        print("README.md: the numbers agree with docs/results.json")
        return 0
    if args.check:
        print(f"README.md: the numbers differ from docs/results.json; run {parser.prog}", file=sys.stderr)
        return 1
    staged = README.with_name(f".{README.name}.tmp")
    staged.write_text(new, encoding="utf-8")
    staged.replace(README)  # atomic: the README is never half-written
    print("README.md: the numbers rewritten from docs/results.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
