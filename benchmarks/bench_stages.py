"""Stage wall times of the last `dvc repro` against the default profile's budgets (2 cores).

Reads ``reports/timing/<stage>.json`` (written by ``lib.stage`` on every run) and compares with
the per-stage budgets of DEVELOPERS.md; `make repro` first to measure the current code.
Writes ``benchmarks/results/stages.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

from lib.stage import STAGE_BUDGET_MIN

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "stages.json"
# minutes on 2 cores (DEVELOPERS.md; the report stage has none there: 1 min here);
# autocorrelation and feature importance share one budget
_SHARED = ("autocorrelation", "feature_importance")
BUDGET_MIN = {
    **{
        k: v
        for k, v in STAGE_BUDGET_MIN.items()
        if k not in ("autocorrelation", "feature_importance")
    },
    "autocorrelation+feature_importance": STAGE_BUDGET_MIN["autocorrelation"]
    + STAGE_BUDGET_MIN["feature_importance"],
}
TOTAL_BUDGET_MIN = 30.0


def main() -> dict:
    """Collect the timings, group them by budget and write the JSON result."""
    walls = {
        p.stem: json.loads(p.read_text())["wall_s"]
        for p in sorted((ROOT / "reports" / "timing").glob("*.json"))
    }
    rows = {}
    for group, budget in BUDGET_MIN.items():
        members = [s for s in group.split("+") if s in walls]
        if members:
            wall_min = sum(walls[s] for s in members) / 60.0
            rows[group] = {
                "wall_min": wall_min,
                "budget_min": budget,
                "ratio": wall_min / budget,
                "within": wall_min <= budget,
            }
    total = sum(walls.values()) / 60.0
    result = {
        "benchmark": "stages",
        "stages": rows,
        "total_wall_min": total,
        "total_budget_min": TOTAL_BUDGET_MIN,
        "all_within": all(r["within"] for r in rows.values()) and total <= TOTAL_BUDGET_MIN,
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    print(json.dumps(main(), indent=2))
