"""``uav-eval``'s results: the episodes' CSV rows, the summary per method, transport and
scenario, transport agreement, McNemar, the markdown and console tables, the figures."""

from __future__ import annotations

import csv
from collections import defaultdict
from dataclasses import asdict
from pathlib import Path
from typing import TextIO

import numpy as np

from policies.evaluation.runs import Row


def read_rows(paths: list[Path]) -> list[Row]:
    """Rows of earlier runs' episodes.csv files (the columns ``Row`` writes); a file with no
    episodes or without those columns is a ValueError naming it."""
    rows: list[Row] = []
    for path in paths:
        before = len(rows)
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = {"method", "transport", "scenario", "instance", "seed", "outcome"} - set(reader.fieldnames or [])
            if missing:
                raise ValueError(f"{path} is not a uav-eval episodes.csv (missing columns {', '.join(sorted(missing))})")
            for d in reader:
                rows.append(Row(d["method"], d["transport"], d["scenario"], int(d["instance"]), int(d["seed"]),
                                d["outcome"], float(d["path_length_m"]), int(d["steps"]),
                                int(d["shield_activations"]), float(d["decision_ms"]),
                                float(d.get("shield_correction_m_s") or "nan"), d.get("collision_kind") or ""))
        if len(rows) == before:
            raise ValueError(f"{path} holds no episodes")
    return rows


def write_rows(path: Path, rows: list[Row]) -> None:
    """``rows`` as an episodes.csv, one column per ``Row`` field (:func:`read_rows` reads it back);
    no rows: the header line ``method`` alone."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(asdict(rows[0]).keys()) if rows else ["method"])
        w.writeheader()
        for r in rows:
            w.writerow(asdict(r))


def summarize(rows: list[Row]) -> list[dict]:
    """Mean ± std over instances per (method, transport, scenario)."""
    groups: dict[tuple, dict[int, list[Row]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        groups[(r.method, r.transport, r.scenario)][r.instance].append(r)
    out = []
    for (method, transport, scenario), by_inst in sorted(groups.items()):
        rates = {k: [] for k in ("goal", "collision", "timeout")}
        paths, ms = [], []
        for inst_rows in by_inst.values():
            n = len(inst_rows)
            for k in rates:
                rates[k].append(sum(r.outcome == k for r in inst_rows) / n)
            paths += [r.path_length_m for r in inst_rows if r.outcome == "goal"]
            ms += [r.decision_ms for r in inst_rows if np.isfinite(r.decision_ms)]
        out.append({
            "method": method, "transport": transport, "scenario": scenario,
            "instances": len(by_inst), "episodes": sum(len(v) for v in by_inst.values()),
            "success_rate": float(np.mean(rates["goal"])), "success_std": float(np.std(rates["goal"])),
            "collision_rate": float(np.mean(rates["collision"])),
            "collision_std": float(np.std(rates["collision"])),
            "timeout_rate": float(np.mean(rates["timeout"])), "timeout_std": float(np.std(rates["timeout"])),
            "path_length_m": float(np.mean(paths)) if paths else float("nan"),
            "decision_ms_p50": float(np.median(ms)) if ms else float("nan"),
            # what the collisions hit, as fractions of all the group's episodes (older CSVs: "unknown")
            "collision_kinds": _fractions([r.collision_kind or "unknown" for v in by_inst.values()
                                           for r in v if r.outcome == "collision"],
                                          sum(len(v) for v in by_inst.values())),
        })
    return out


def _fractions(kinds: list[str], n: int) -> dict[str, float]:
    return {k: kinds.count(k) / n for k in sorted(set(kinds))}


def agreement(rows: list[Row], result=lambda r: r.outcome) -> list[dict]:
    """Per (method, scenario): fraction of matched episodes whose outcomes agree across transports
    (``result``: what must agree; uav-missions compares a mission's outcome and legs reached)."""
    by_key: dict[tuple, dict[str, object]] = defaultdict(dict)
    for r in rows:
        by_key[(r.method, r.scenario, r.instance, r.seed)][r.transport] = result(r)
    acc: dict[tuple, list[bool]] = defaultdict(list)
    for (method, scenario, _i, _s), outs in by_key.items():
        if len(outs) >= 2:
            acc[(method, scenario)].append(len(set(outs.values())) == 1)
    return [{"method": m, "scenario": s, "episodes": len(v), "agreement": float(np.mean(v))}
            for (m, s), v in sorted(acc.items())]


def mcnemar_rows(rows: list[Row]) -> list[dict]:
    """Two-sided exact McNemar on success between every two methods, per transport, over all
    matched episodes and per scenario."""
    from policies.evaluation.stats import pairwise

    out: list[dict] = []
    for transport in sorted({r.transport for r in rows}):
        outcomes: dict[str, dict[tuple, bool]] = defaultdict(dict)
        for r in rows:
            if r.transport == transport:
                outcomes[r.method][(r.scenario, r.instance, r.seed)] = r.outcome == "goal"
        scenarios = sorted({r.scenario for r in rows})
        out += [{"transport": transport, **m.as_dict()}
                for m in pairwise(outcomes, scenarios if len(scenarios) > 1 else None)]
    return out


def write_figures(folder: Path, summary: list[dict], methods: list[str], scenarios: list[str],
             weights: str | None, out: TextIO) -> None:
    """Success bars, and each scenario's first test episode (instance 0, seed 0) flown by
    every in-process method, as PNGs in ``folder``."""
    from policies.evaluation.plots import fly_traced, plot_bars, plot_trajectories

    print(f"figure {plot_bars(summary, folder / 'success.png')}", file=out)
    for sc in scenarios:
        traces = [fly_traced(m, sc, 0, 0, weights=weights) for m in methods]
        path = plot_trajectories(traces, folder / f"trajectories-{sc}.png", f"scenario {sc}, instance 0, seed 0")
        print(f"figure {path}", file=out)


def _pm(rate: float, std: float, instances: int) -> str:
    """``rate ± std`` in %, the ± only where there is a spread to show (two or more instances)."""
    return f"{100 * rate:.2f} ± {100 * std:.2f}" if instances > 1 else f"{100 * rate:.2f}"


def _mean(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def markdown_table(summary: list[dict]) -> str:
    """The summary as a markdown table (mean ± std over instances, the ± shown from two
    instances on), one average per method and transport; the shape of docs/results.md."""
    lines = ["| scenario | method | transport | episodes | success % | collision % | timeout % | path m | ms p50 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in sorted(summary, key=lambda r: (r["scenario"], r["transport"], -r["success_rate"])):
        n = s["instances"]
        lines.append(f"| {s['scenario']} | {s['method']} | {s['transport']} | {s['episodes']} "
                     f"| {_pm(s['success_rate'], s['success_std'], n)} "
                     f"| {_pm(s['collision_rate'], s['collision_std'], n)} "
                     f"| {_pm(s['timeout_rate'], s['timeout_std'], n)} "
                     f"| {s['path_length_m']:.2f} | {s['decision_ms_p50']:.3f} |")
    for m, t in sorted({(s["method"], s["transport"]) for s in summary}):
        rows = [s for s in summary if s["method"] == m and s["transport"] == t]
        lines.append(f"| **average** | {m} | {t} | {sum(r['episodes'] for r in rows)} "
                     f"| **{100 * _mean([r['success_rate'] for r in rows]):.2f}** "
                     f"| {100 * _mean([r['collision_rate'] for r in rows]):.2f} "
                     f"| {100 * _mean([r['timeout_rate'] for r in rows]):.2f} "
                     f"| {_mean([r['path_length_m'] for r in rows]):.2f} | |")
    kinds = [_kinds_line(m, t, [s for s in summary if s["method"] == m and s["transport"] == t])
             for m, t in sorted({(s["method"], s["transport"]) for s in summary})]
    kinds = [k for k in kinds if k]
    return "\n".join(lines) + "\n" + ("\n" + "\n".join(kinds) + "\n" if kinds else "")


def _kinds_line(method: str, transport: str, rows: list[dict]) -> str:
    """What a method's collisions hit, in % of its episodes, summed over the scenarios (empty
    without collisions)."""
    n = sum(r["episodes"] for r in rows)
    counts: dict[str, float] = defaultdict(float)
    for r in rows:
        for kind, frac in r.get("collision_kinds", {}).items():
            counts[kind] += frac * r["episodes"]
    if not counts:
        return ""
    parts = ", ".join(f"{kind} {100 * c / n:.2f} %" for kind, c in sorted(counts.items()))
    return f"collisions of {method} ({transport}), by what they hit, of its {n} episodes: {parts}"


def mcnemar_line(t: dict) -> str:
    """One McNemar comparison in words: who alone reached the goal in how many matched episodes."""
    return (f"mcnemar {t['first']} vs {t['second']} ({t['transport']}, {t['scope']}): of {t['matched']} "
            f"matched episodes only {t['first']} reached the goal in {t['only_first']}, only {t['second']} "
            f"in {t['only_second']}; exact two-sided p = {t['p_value']:.4g}")


def print_table(summary: list[dict], out: TextIO) -> None:
    print(f"{'method':20s} {'transport':9s} {'scen':5s} {'n':>5s} {'success %':>13s} {'collision %':>13s} "
          f"{'timeout %':>12s} {'path m':>7s} {'ms p50':>7s}", file=out)
    for s in summary:
        n = s["instances"]
        print(f"{s['method']:20s} {s['transport']:9s} {s['scenario']:5s} {s['episodes']:5d} "
              f"{_pm(s['success_rate'], s['success_std'], n):>13s} "
              f"{_pm(s['collision_rate'], s['collision_std'], n):>13s} "
              f"{_pm(s['timeout_rate'], s['timeout_std'], n):>12s} "
              f"{s['path_length_m']:7.2f} {s['decision_ms_p50']:7.3f}", file=out)
