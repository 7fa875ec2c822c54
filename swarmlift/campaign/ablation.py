"""What each addition buys: an ablation grid's runs.csv as a table.

    PYTHONPATH=. python -m swarmlift.campaign.ablation campaigns/ablation/runs.csv

Per cell (factor/level) and method: median over repeats of the flights' median / p95 / max
payload tracking error over the carry and hold (from transport start), collisions, robots
down, and the change of the median against
`dissipative` (all additions on). A `dissipative-no_X` row that is worse than `dissipative`
says what X buys in that cell; `dissipative_paper` is the law with none of them.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from swarmlift.campaign.runner import read_rows


def _f(r: dict, k: str) -> float:
    try:
        return float(r.get(k))
    except (TypeError, ValueError):
        return float("nan")


def _num(x: float, digits: int) -> str:
    return f"{x:.{digits}f}" if np.isfinite(x) else "-"


def ablation_table(csv_path: str | Path, reference: str = "dissipative") -> str:
    """Markdown table of runs.csv (errored flights are counted, not used)."""
    rows = read_rows(csv_path)
    cells: dict = {}
    for r in rows:
        cells.setdefault((r["factor"], r["level"]), {}).setdefault(r["method"], []).append(r)
    lines = ["| cell | method | flights | median m | p95 m | max m | collisions | down | median vs "
             f"{reference} |", "|---|---|---|---|---|---|---|---|---|"]
    for (fac, lvl), by in cells.items():
        def med(rs, k):
            v = [_f(r, k) for r in rs if not r.get("error")]
            v = [x for x in v if np.isfinite(x)]
            return float(np.median(v)) if v else float("nan")
        ref = med(by.get(reference, []), "tracking_error_carry_median_m")
        for m, rs in by.items():
            e = med(rs, "tracking_error_carry_median_m")
            rel = f"{e / ref:.2f}x" if np.isfinite(ref) and ref > 0 and np.isfinite(e) else "-"
            cells_txt = [_num(e, 3), _num(med(rs, "tracking_error_carry_p95_m"), 3), _num(med(rs, "tracking_error_carry_max_m"), 3),
                         _num(med(rs, "collisions"), 0), _num(med(rs, "robots_down"), 0)]
            lines.append(f"| {fac}/{lvl} | {m} | {len(rs)} | " + " | ".join(cells_txt) + f" | {rel} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or not Path(argv[0]).is_file():
        print("usage: python -m swarmlift.campaign.ablation RUNS.csv", file=sys.stderr)
        return 2
    print(ablation_table(argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
