"""Campaign results: Markdown table (median, IQR per method and cell; dissipative/baseline ratio
per factor next to the paper's), Fig. 5-like box plots, and the fault Monte Carlo's success rate
with a Wilson interval. Input is runs.csv only, so a table can be rebuilt from a partial campaign.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from pathlib import Path

import numpy as np

from swarmlift.campaign.runner import read_rows

METHOD_ORDER = ["dissipative", "formation", "payload_leader"]
METHOD_COLOUR = {"dissipative": "0.55", "formation": "tab:red", "payload_leader": "tab:green"}
PAPER_RATIO = {"capability": 0.20, "cable_uncertainty": 0.68, "perception": 0.555, "load": 0.219}
FACTOR_TITLE = {"cable_uncertainty": "A  cable-length uncertainty", "capability": "B  capability",
                "load": "C  payload mass", "perception": "D  perception range"}


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % for z = 1.96)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def _f(x) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return v


def _truthy(x) -> bool:
    return str(x).strip().lower() in ("true", "1", "yes")


def latest_rows(rows: list[dict]) -> list[dict]:
    """One row per key (the last written wins: a retried failure replaces the failure)."""
    by = OrderedDict()
    for r in rows:
        by[r["key"]] = r
    return list(by.values())


def cells(rows: list[dict]) -> "OrderedDict[tuple[str, str], dict[str, list[dict]]]":
    """(factor, level) -> method -> rows, in first-seen order."""
    out: OrderedDict = OrderedDict()
    for r in rows:
        out.setdefault((r["factor"], r["level"]), {}).setdefault(r["method"], []).append(r)
    return out


def errors_of(rows: list[dict]) -> np.ndarray:
    """Per-flight median tracking errors of the flights that produced one (crashes excluded)."""
    e = np.array([_f(r.get("tracking_error_median_m")) for r in rows], dtype=float)
    return e[np.isfinite(e)]


def stats(rows: list[dict]) -> dict:
    e = errors_of(rows)
    ok = sum(_truthy(r.get("success")) for r in rows)
    crashed = sum(bool(r.get("error")) for r in rows)
    if e.size:
        q1, med, q3 = np.percentile(e, [25, 50, 75])
    else:
        q1 = med = q3 = float("nan")
    return {"n": len(rows), "n_err": int(e.size), "median": float(med), "q1": float(q1), "q3": float(q3),
            "iqr": float(q3 - q1), "success": ok, "crashed": crashed}


def factor_ratios(rows: list[dict]) -> dict[str, dict[str, float]]:
    """factor -> baseline -> median(dissipative errors) / median(baseline errors), pooling the
    factor's levels (how we read the paper's one number per factor)."""
    out: dict[str, dict[str, float]] = {}
    factors = list(OrderedDict.fromkeys(r["factor"] for r in rows))
    for fac in factors:
        fr = [r for r in rows if r["factor"] == fac]
        d = errors_of([r for r in fr if r["method"] == "dissipative"])
        for base in ("formation", "payload_leader"):
            b = errors_of([r for r in fr if r["method"] == base])
            if d.size and b.size and np.median(b) > 0:
                out.setdefault(fac, {})[base] = float(np.median(d) / np.median(b))
    return out


def _fmt(x: float, nd: int = 2) -> str:
    return "-" if not np.isfinite(x) else f"{x:.{nd}f}"


def markdown_table(rows: list[dict], paper_ratio: dict | None = None, title: str = "Campaign") -> str:
    rows = latest_rows(rows)
    paper = dict(PAPER_RATIO, **(paper_ratio or {}))
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    lines = [f"# {title}", "",
             "Payload tracking error per flight = median over the flight of |payload - reference| (m).",
             "Each cell: median over flights [IQR q1-q3] (flights with a result / flights; success count).", ""]
    head = "| factor | level | " + " | ".join(methods) + " |"
    lines += [head, "|" + "---|" * (2 + len(methods))]
    for (fac, lev), by in cells(rows).items():
        parts = []
        for m in methods:
            s = stats(by.get(m, []))
            parts.append(f"{_fmt(s['median'])} [{_fmt(s['q1'])}-{_fmt(s['q3'])}] "
                         f"({s['n_err']}/{s['n']}; ok {s['success']})" if s["n"] else "-")
        lines.append(f"| {fac} | {lev} | " + " | ".join(parts) + " |")
    ratios = factor_ratios(rows)
    if ratios:
        lines += ["", "## Dissipative / baseline tracking-error ratio per factor", "",
                  "Ratio of the medians of per-flight errors, all levels of the factor pooled.", "",
                  "| factor | dissipative/formation | dissipative/payload_leader | paper (dissipative/existing) |",
                  "|---|---|---|---|"]
        for fac, rb in ratios.items():
            p = paper.get(fac)
            lines.append(f"| {fac} | {_fmt(rb.get('formation', float('nan')), 3)} | "
                         f"{_fmt(rb.get('payload_leader', float('nan')), 3)} | "
                         f"{'-' if p is None else f'{p:.3f}'} |")
    errs = [r for r in rows if r.get("error")]
    if errs:
        lines += ["", f"## Crashed runs ({len(errs)})", ""]
        lines += [f"- `{r['key']}`: {r['error']}" for r in errs[:30]]
    return "\n".join(lines) + "\n"


def fault_report(rows: list[dict], title: str = "Fault Monte Carlo") -> tuple[str, dict]:
    rows = latest_rows(rows)
    lines = [f"# {title}", "", "Success = the mission's own success criteria (summary.json `success`).", "",
             "| method | case | flights | successes | rate | Wilson 95 % CI |", "|---|---|---|---|---|---|"]
    result = {}
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    for m in methods:
        mr = [r for r in rows if r["method"] == m]
        for (fac, lev), by in list(cells(mr).items()) + [(("all", "all"), {m: mr})]:
            rr = by.get(m, [])
            k = sum(_truthy(r.get("success")) for r in rr)
            lo, hi = wilson_interval(k, len(rr))
            rate = k / len(rr) if rr else float("nan")
            lines.append(f"| {m} | {lev if fac != 'all' else '**all cases**'} | {len(rr)} | {k} | "
                         f"{_fmt(100 * rate, 1)} % | {_fmt(100 * lo, 1)}-{_fmt(100 * hi, 1)} % |")
            if fac == "all":
                result[m] = {"n": len(rr), "successes": k, "rate": rate, "ci95": [lo, hi]}
    lines += ["", "Paper (field tests, dissipative): 94 % success over the fault cases."]
    return "\n".join(lines) + "\n", result


def plot_factors(rows: list[dict], out_dir: str | Path) -> list[Path]:
    """One box plot per factor (levels on x, methods side by side, like Fig. 5 A-D) and a combined
    2x2 figure. Returns the PNG paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    rows = latest_rows(rows)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    by_factor: OrderedDict = OrderedDict()
    for (fac, lev), by in cells(rows).items():
        by_factor.setdefault(fac, OrderedDict())[lev] = by
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    paths = []

    def draw(ax, fac, levels):
        w = 0.8 / max(1, len(methods))
        for j, m in enumerate(methods):
            data = [errors_of(levels[lev].get(m, [])) for lev in levels]
            pos = [i + (j - (len(methods) - 1) / 2) * w for i in range(len(levels))]
            keep = [(p, d) for p, d in zip(pos, data) if d.size]
            if keep:
                bp = ax.boxplot([d for _, d in keep], positions=[p for p, _ in keep], widths=w * 0.9,
                                patch_artist=True, showfliers=True, manage_ticks=False)
                for box in bp["boxes"]:
                    box.set_facecolor(METHOD_COLOUR.get(m, "tab:blue"))
                    box.set_alpha(0.8)
        ax.set_xticks(range(len(levels)))
        ax.set_xticklabels(list(levels))
        ax.set_title(FACTOR_TITLE.get(fac, fac), loc="left")
        ax.set_ylabel("tracking error (m)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(handles=[Patch(color=METHOD_COLOUR.get(m, "tab:blue"), label=m) for m in methods],
                  fontsize=7, loc="upper left")

    for fac, levels in by_factor.items():
        fig, ax = plt.subplots(figsize=(5, 3.6))
        draw(ax, fac, levels)
        fig.tight_layout()
        p = out_dir / f"fig5_{fac}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    if by_factor:
        nf = len(by_factor)
        ncol = 2 if nf > 1 else 1
        nrow = int(math.ceil(nf / ncol))
        fig, axes = plt.subplots(nrow, ncol, figsize=(5 * ncol, 3.6 * nrow), squeeze=False)
        for ax, (fac, levels) in zip(axes.flat, by_factor.items()):
            draw(ax, fac, levels)
        for ax in list(axes.flat)[nf:]:
            ax.set_visible(False)
        fig.tight_layout()
        p = out_dir / "fig5.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def in_grid_order(rows: list[dict], order: list[tuple[str, str]] | None) -> list[dict]:
    """Rows sorted by the grid's (factor, level) order (a resumed or merged runs.csv lists cells
    in the order they were flown); cells not in `order` keep their place after the known ones."""
    if not order:
        return rows
    rank = {cell: k for k, cell in enumerate(order)}
    return sorted(rows, key=lambda r: rank.get((r.get("factor"), r.get("level")), len(rank)))


def write_report(csv_path: str | Path, out_dir: str | Path, kind: str = "benchmark",
                 paper_ratio: dict | None = None, title: str = "Campaign",
                 order: list[tuple[str, str]] | None = None) -> dict:
    """Write results.md (and PNGs for a benchmark) next to runs.csv, cells in the grid's order
    (`order`: (factor, level label) pairs). Returns what it wrote."""
    rows = in_grid_order(read_rows(csv_path), order)
    out_dir = Path(out_dir)
    out = {"rows": len(rows)}
    if kind == "faults":
        text, res = fault_report(rows, title)
        out["success"] = res
    else:
        text = markdown_table(rows, paper_ratio, title)
        out["ratios"] = factor_ratios(latest_rows(rows))
        out["plots"] = [str(p) for p in plot_factors(rows, out_dir)]
    (out_dir / "results.md").write_text(text)
    out["table"] = str(out_dir / "results.md")
    return out
