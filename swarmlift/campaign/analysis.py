"""Campaign results: Markdown tables (per cell and method: median, p95, max of the tracking error
over the transport window and the success rate; per cell the figures that show a factor binds:
thrust saturation and neighbours seen), the ratio table (each dissipative variant / each
baseline, with a seeded paired bootstrap 95 % interval) next to the paper's, Fig. 5-like box
plots, and the fault Monte Carlo's success rate with a Wilson interval. Input is runs.csv only,
so a table can be rebuilt from a partial campaign.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from pathlib import Path

import numpy as np

from swarmlift.campaign.runner import read_rows

METHOD_ORDER = ["dissipative_paper", "dissipative", "formation", "payload_leader"]
METHOD_COLOUR = {"dissipative_paper": "0.3", "dissipative": "0.7", "formation": "tab:red",
                 "payload_leader": "tab:green"}
NUMERATORS = ("dissipative_paper", "dissipative")     # the paper's law and ours, each against ...
BASELINES = ("formation", "payload_leader")           # ... the existing approaches
PAPER_RATIO = {"capability": 0.20, "cable_uncertainty": 0.68, "perception": 0.555, "load": 0.219}
FACTOR_TITLE = {"cable_uncertainty": "A  cable-length uncertainty", "capability": "B  capability",
                "load": "C  payload mass", "perception": "D  perception range", "wind": "E  wind"}
ERROR_COLUMN = "tracking_error_carry_median_m"        # per-flight error (transport window)
P95_COLUMN, MAX_COLUMN = "tracking_error_carry_p95_m", "tracking_error_carry_max_m"
LEGACY_ERROR_COLUMN = "tracking_error_median_m"       # runs.csv written before the transport window
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 12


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


def _column(rows: list[dict], name: str) -> np.ndarray:
    return np.array([_f(r.get(name)) for r in rows], dtype=float)


def errors_of(rows: list[dict]) -> np.ndarray:
    """Per-flight median tracking errors (transport window) of the flights that produced one
    (crashes excluded). A runs.csv from before the transport window falls back to the old
    whole-flight column."""
    col = ERROR_COLUMN if not rows or ERROR_COLUMN in rows[0] else LEGACY_ERROR_COLUMN
    e = _column(rows, col)
    return e[np.isfinite(e)]


def _finite(x: np.ndarray) -> np.ndarray:
    return x[np.isfinite(x)]


def stats(rows: list[dict]) -> dict:
    """One cell of one method. median: median over flights of the flight's median error; q1/q3
    its quartiles; p95: median over flights of the flight's 95th percentile; max: the worst
    flight's max; success: count and rate of the mission's own verdict."""
    e = errors_of(rows)
    ok = sum(_truthy(r.get("success")) for r in rows)
    crashed = sum(bool(r.get("error")) for r in rows)
    if e.size:
        q1, med, q3 = np.percentile(e, [25, 50, 75])
    else:
        q1 = med = q3 = float("nan")
    p95, mx = _finite(_column(rows, P95_COLUMN)), _finite(_column(rows, MAX_COLUMN))
    return {"n": len(rows), "n_err": int(e.size), "median": float(med), "q1": float(q1), "q3": float(q3),
            "iqr": float(q3 - q1), "p95": float(np.median(p95)) if p95.size else float("nan"),
            "max": float(mx.max()) if mx.size else float("nan"), "success": ok,
            "success_rate": ok / len(rows) if rows else float("nan"), "crashed": crashed}


def bite(rows: list[dict]) -> dict:
    """What shows that a cell's factor binds, over all its flights (every method):
    thrust_saturated_fraction median and max, neighbours_seen_mean mean (NaN: not recorded)."""
    sat = _finite(_column(rows, "thrust_saturated_fraction"))
    seen = _finite(_column(rows, "neighbours_seen_mean"))
    return {"sat_median": float(np.median(sat)) if sat.size else float("nan"),
            "sat_max": float(sat.max()) if sat.size else float("nan"),
            "seen_mean": float(seen.mean()) if seen.size else float("nan")}


def _paired_units(rows: list[dict], num: str, den: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per level of one factor: the (numerator, denominator) errors of the repeats both methods
    flew with a result (same seed: common random numbers), as two aligned arrays; levels and
    repeats in sorted order, so the bootstrap does not depend on the order of the rows."""
    out = []
    for lev in sorted({r["level"] for r in rows}):
        by = {}
        for r in rows:
            if r["level"] == lev and r["method"] in (num, den):
                by.setdefault(r["repeat"], {})[r["method"]] = r
        pairs = [(errors_of([d[num]]), errors_of([d[den]])) for _, d in sorted(by.items(), key=lambda kv: int(kv[0]))
                 if num in d and den in d]
        pairs = [(a[0], b[0]) for a, b in pairs if a.size and b.size]
        if pairs:
            out.append((np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])))
    return out


def ratio_point(units: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """median(numerator errors) / median(denominator errors) over every unit (levels pooled)."""
    if not units:
        return float("nan")
    den = np.median(np.concatenate([b for _, b in units]))
    return float(np.median(np.concatenate([a for a, _ in units])) / den) if den > 0 else float("nan")


def ratio_with_interval(units: list[tuple[np.ndarray, np.ndarray]], resamples: int = BOOTSTRAP_RESAMPLES,
                        seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """median(numerator errors) / median(denominator errors), all levels pooled, and its 95 %
    percentile bootstrap interval: repeats resampled with replacement within each level (the
    design stays balanced), numerator and denominator together (paired by seed). Seeded: the
    same rows give the same interval. (nan, nan, nan) without data."""
    point = ratio_point(units)
    if not np.isfinite(point):
        return (float("nan"),) * 3
    rng = np.random.default_rng(seed)
    idx = [rng.integers(0, len(a), size=(resamples, len(a))) for a, _ in units]
    bn = np.concatenate([a[i] for (a, _), i in zip(units, idx)], axis=1)
    bd = np.concatenate([b[i] for (_, b), i in zip(units, idx)], axis=1)
    md = np.median(bd, axis=1)
    r = np.median(bn, axis=1)[md > 0] / md[md > 0]
    lo, hi = np.percentile(r, [2.5, 97.5]) if r.size else (float("nan"), float("nan"))
    return point, float(lo), float(hi)


def factor_ratios(rows: list[dict], with_interval: bool = False) -> dict[str, dict[str, float]]:
    """factor -> "numerator/baseline" -> median(numerator errors) / median(baseline errors),
    pooling the factor's levels over the repeats both methods flew (how we read the paper's one
    number per factor); with_interval: (ratio, lo, hi) with the bootstrap 95 % interval.
    Numerators: dissipative_paper and dissipative, whichever the rows have."""
    out: dict[str, dict] = {}
    for fac in OrderedDict.fromkeys(r["factor"] for r in rows):
        fr = [r for r in rows if r["factor"] == fac]
        have = {r["method"] for r in fr}
        for num in NUMERATORS:
            for base in BASELINES:
                if num not in have or base not in have:
                    continue
                units = _paired_units(fr, num, base)
                res = ratio_with_interval(units) if with_interval else ratio_point(units)
                if np.all(np.isfinite(res)):
                    out.setdefault(fac, {})[f"{num}/{base}"] = res
    return out


def _fmt(x: float, nd: int = 2) -> str:
    return "-" if not np.isfinite(x) else f"{x:.{nd}f}"


def markdown_table(rows: list[dict], paper_ratio: dict | None = None, title: str = "Campaign") -> str:
    rows = latest_rows(rows)
    paper = dict(PAPER_RATIO, **(paper_ratio or {}))
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    methods += sorted({r["method"] for r in rows} - set(methods))
    lines = [f"# {title}", "",
             "Payload tracking error per flight = |payload - reference| over the transport window (from",
             "`controller.transport_start_s`: lift, carry, hold; not the rest before it), in metres.",
             "Each cell: median over flights of the flight's median [IQR]; p95 = median over flights of the",
             "flight's 95th percentile; max = worst flight's max; ok = successes / flights.", ""]
    head = "| factor | level | " + " | ".join(methods) + " |"
    lines += [head, "|" + "---|" * (2 + len(methods))]
    for (fac, lev), by in cells(rows).items():
        parts = []
        for m in methods:
            s = stats(by.get(m, []))
            parts.append(f"{_fmt(s['median'])} [{_fmt(s['q1'])}-{_fmt(s['q3'])}] p95 {_fmt(s['p95'])} "
                         f"max {_fmt(s['max'])}; ok {s['success']}/{s['n']}" if s["n"] else "-")
        lines.append(f"| {fac} | {lev} | " + " | ".join(parts) + " |")
    lines += ["", "## Does the factor bind?", "",
              "Over every flight of the cell (all methods): thrust_saturated_fraction = share of the",
              "transport window in which a robot had a rotor commanded at full (max over robots; median and",
              "max over flights); neighbours seen = confirmed neighbour tracks per robot, mean.", "",
              "| factor | level | thrust saturated (median / max) | neighbours seen |", "|---|---|---|---|"]
    for (fac, lev), by in cells(rows).items():
        b = bite([r for rr in by.values() for r in rr])
        lines.append(f"| {fac} | {lev} | {_fmt(b['sat_median'], 3)} / {_fmt(b['sat_max'], 3)} | "
                     f"{_fmt(b['seen_mean'], 2)} |")
    ratios = factor_ratios(rows, with_interval=True)
    if ratios:
        pairs = list(OrderedDict.fromkeys(k for rb in ratios.values() for k in rb))
        lines += ["", "## Tracking-error ratio per factor", "",
                  "median(numerator errors) / median(baseline errors), all levels of the factor pooled, over",
                  f"the repeats both methods flew (same seeds); [95 % paired bootstrap, {BOOTSTRAP_RESAMPLES}",
                  f"resamples within each level, seed {BOOTSTRAP_SEED}]. Paper: dissipative / existing approaches.", "",
                  "| factor | " + " | ".join(pairs) + " | paper |", "|" + "---|" * (2 + len(pairs))]
        for fac, rb in ratios.items():
            p = paper.get(fac)
            cells_txt = [f"{rb[k][0]:.3f} [{rb[k][1]:.3f}-{rb[k][2]:.3f}]" if k in rb else "-" for k in pairs]
            lines.append(f"| {fac} | " + " | ".join(cells_txt) + f" | {'-' if p is None else f'{p:.3f}'} |")
    cpu = _finite(_column(rows, "cpu_s"))
    if cpu.size:
        sim = _finite(_column(rows, "sim_s"))
        lines += ["", f"Cost: {cpu.size} flights, {cpu.sum():.0f} CPU s in the flights (cpu_s: the flying "
                  f"process's CPU time), {cpu.mean():.1f} s per flight"
                  + (f", {cpu.sum() / sim.sum():.3f} CPU s per simulated second." if sim.size and sim.sum() > 0 else ".")]
    errs = [r for r in rows if r.get("error")]
    if errs:
        lines += ["", f"## Crashed runs ({len(errs)})", ""]
        lines += [f"- `{r['key']}`: {r['error']}" for r in errs[:30]]
    return "\n".join(lines) + "\n"


def _bin(col: str, split: float, below: str, above: str):
    def f(r: dict):
        v = _f(r.get(col))
        return None if not np.isfinite(v) else (below if v < split else above)
    return f


def _cable_bin(r: dict):
    lo, hi = _f(r.get("cable_scale_min")), _f(r.get("cable_scale_max"))
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return None
    return "within +-25 %" if max(1 - lo, hi - 1) < 0.25 else "beyond +-25 %"


def _motor_bin(r: dict):
    v = str(r.get("motor_failure_motor") or "")
    return None if not v else ("all motors" if v == "all" else "one motor")


# per fault kind: (kind, row -> variant or None); every combined-fault flight has every kind, so
# a kind's rows split the flights by how hard that fault was (docs/CAMPAIGN.md)
FAULT_KINDS = [
    ("motor failure", _motor_bin),
    ("motor failure time", _bin("motor_failure_t_s", 21.5, "15-21.5 s", "21.5-28 s")),
    ("link loss", _bin("link_loss_duration_s", 3.0, "1-3 s", "3-5 s")),
    ("link model loss", _bin("link_loss_rate", 0.05, "< 5 %", ">= 5 %")),
    ("link latency", _bin("link_latency_s", 0.06, "< 60 ms", ">= 60 ms")),
    ("payload mass", _bin("payload_mass_scale", 1.0, "x 0.75-1", "x 1-1.25")),
    ("cable lengths", _cable_bin),
    ("GNSS glitch", _bin("gnss_glitch_duration_s", 2.0, "1-2 s", "2-3 s")),
    ("perception dropout", _bin("perception_dropout_duration_s", 3.5, "2-3.5 s", "3.5-5 s")),
]
FIRST_FAILURES = ("contact", "robot_down", "dropped", "released", "delivered", "other", "error")
WORST_LISTED = 10


def _rate_cell(rr: list[dict]) -> str:
    k = sum(_truthy(r.get("success")) for r in rr)
    lo, hi = wilson_interval(k, len(rr))
    return f"{k}/{len(rr)} {_fmt(100 * k / len(rr), 0)} % [{_fmt(100 * lo, 0)}-{_fmt(100 * hi, 0)}]" if rr else "-"


def _fault_text(r: dict) -> str:
    """A flight's drawn faults in one line (runs.csv fault columns)."""
    parts = []
    if r.get("motor_failure_robot"):
        parts.append(f"motor {r.get('motor_failure_motor')} of robot {r['motor_failure_robot']} at "
                     f"{_fmt(_f(r.get('motor_failure_t_s')), 1)} s")
    if r.get("link_loss_robot"):
        parts.append(f"link of robot {r['link_loss_robot']} lost {_fmt(_f(r.get('link_loss_duration_s')), 1)} s at "
                     f"{_fmt(_f(r.get('link_loss_t_s')), 1)} s")
    if r.get("link_loss_rate"):
        parts.append(f"links {_fmt(100 * _f(r['link_loss_rate']), 1)} % loss, "
                     f"{_fmt(1000 * _f(r.get('link_latency_s')), 0)} ms")
    if r.get("payload_mass_scale"):
        parts.append(f"payload x {_fmt(_f(r['payload_mass_scale']), 2)}")
    if r.get("cable_scale_min"):
        parts.append(f"cables x {_fmt(_f(r['cable_scale_min']), 2)}-{_fmt(_f(r.get('cable_scale_max')), 2)}")
    if r.get("gnss_glitch_robot"):
        parts.append(f"GNSS glitch robot {r['gnss_glitch_robot']} at {_fmt(_f(r.get('gnss_glitch_t_s')), 1)} s")
    if r.get("perception_dropout_robot"):
        parts.append(f"perception off robot {r['perception_dropout_robot']} at "
                     f"{_fmt(_f(r.get('perception_dropout_t_s')), 1)} s")
    return "; ".join(parts)


def fault_report(rows: list[dict], title: str = "Fault Monte Carlo") -> tuple[str, dict]:
    """Success rate (Wilson 95 %) per method, per case and overall; for rows with the combined-fault
    columns also per fault kind, the first failed criterion, and the worst flights."""
    rows = latest_rows(rows)
    lines = [f"# {title}", "", ("Success = the mission's own strict criteria (summary.json `success`: delivered and "
                                "released, not dropped, nobody down, no contact between healthy robots)."), "",
             "| method | case | flights | successes | rate | Wilson 95 % CI |", "|---|---|---|---|---|---|"]
    result = {}
    methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in rows)]
    methods += sorted({r["method"] for r in rows} - set(methods))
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
    if any(r.get("first_failure") not in (None, "") for r in rows):
        lines += ["", "## First failed criterion", "",
                  ("Of contact, robot_down and dropped the earliest in the flight; else released (the payload "
                   "was not let go) or delivered (not within the tolerance / not at rest); error: the flight crashed."),
                  "",
                  "| method | flights | failed | " + " | ".join(FIRST_FAILURES) + " |",
                  "|" + "---|" * (3 + len(FIRST_FAILURES))]
        for m in methods:
            mr = [r for r in rows if r["method"] == m]
            counts = [sum(r.get("first_failure") == f for r in mr) for f in FIRST_FAILURES]
            lines.append(f"| {m} | {len(mr)} | {sum(counts)} | " + " | ".join(str(c) for c in counts) + " |")
            result.setdefault(m, {})["first_failure"] = dict(zip(FIRST_FAILURES, counts))
    kinds = [(name, f) for name, f in FAULT_KINDS if any(f(r) is not None for r in rows)]
    if kinds:
        lines += ["", "## Per fault kind", "",
                  ("Every flight has every fault; each kind splits the flights by how hard its fault was. "
                   "Cell: successes/flights, rate [Wilson 95 %]."), "",
                  "| fault kind | variant | " + " | ".join(methods) + " |", "|" + "---|" * (2 + len(methods))]
        for name, f in kinds:
            for variant in sorted({f(r) for r in rows} - {None}):
                cells_txt = [_rate_cell([r for r in rows if r["method"] == m and f(r) == variant]) for m in methods]
                lines.append(f"| {name} | {variant} | " + " | ".join(cells_txt) + " |")
    failed = [r for r in rows if not _truthy(r.get("success"))]
    if failed and any(r.get("faults") for r in failed):
        rank = {f: k for k, f in enumerate(("error", "dropped", "robot_down", "released", "delivered", "contact"))}
        worst = sorted(failed, key=lambda r: (rank.get(r.get("first_failure"), 9),
                                              -len(str(r.get("failed_criteria") or "").split(";")),
                                              -_f(r.get("tracking_error_carry_max_m")) if np.isfinite(
                                                  _f(r.get("tracking_error_carry_max_m"))) else 0.0))
        lines += ["", f"## Worst flights ({min(WORST_LISTED, len(worst))} listed, {len(failed)} failed)", "",
                  "| key | seed | first failure | failed criteria | faults drawn |", "|---|---|---|---|---|"]
        for r in worst[:WORST_LISTED]:
            lines.append(f"| `{r['key']}` | {r.get('seed')} | {r.get('first_failure') or '-'} | "
                         f"{r.get('failed_criteria') or r.get('error') or '-'} | {_fault_text(r)} |")
    cpu = _finite(_column(rows, "cpu_s"))
    if cpu.size:
        sim = _finite(_column(rows, "sim_s"))
        lines += ["", f"Cost: {cpu.size} flights, {cpu.sum():.0f} CPU s in the flights, {cpu.mean():.1f} s per flight "
                  f"(max {cpu.max():.1f})" + (f", {cpu.sum() / sim.sum():.3f} CPU s per simulated second."
                                              if sim.size and sim.sum() > 0 else ".")]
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
        out["ratios"] = factor_ratios(latest_rows(rows), with_interval=True)
        out["plots"] = [str(p) for p in plot_factors(rows, out_dir)]
    (out_dir / "results.md").write_text(text)
    out["table"] = str(out_dir / "results.md")
    return out
