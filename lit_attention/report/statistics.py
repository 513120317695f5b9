"""Aggregate ``result.json`` files over training seeds into mean +/- std tables (the thesis
reports every number as the mean and standard deviation over three training runs), with the
pooled success rate's Wilson 95% interval and an exact McNemar test for two rows evaluated on
the same test trajectories: 100 trajectories leave about +/-10 points of doubt at 50%."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def load_results(run_dirs: list[Path], filename: str = "result.json") -> list[dict]:
    return [json.loads((d / filename).read_text()) for d in run_dirs]


def aggregate(name: str, results: list[dict]) -> dict:
    """Mean and (population) standard deviation of success rate and final distance."""
    success = np.array([r["success_rate"] for r in results]) * 100
    distance = np.array([r["mean_final_distance"] for r in results]) * 100
    return {
        "name": name,
        "runs": len(results),
        "success_rate_pct": [float(success.mean()), float(success.std())],
        "final_distance_cm": [float(distance.mean()), float(distance.std())],
        "per_run_success_pct": [float(v) for v in success],
        "pooled_success": _pooled(results),
        "success_by_start_yaw_pct": _mean_by_band(results),
    }


def _pooled(results: list[dict]) -> dict:
    """All runs' episodes together: successes, episodes and the Wilson 95% interval (%)."""
    wins = outcomes(results)
    low, high = wilson_interval(sum(wins), len(wins))
    return {"successes": sum(wins), "episodes": len(wins), "interval_pct": [100 * low, 100 * high]}


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95% for ``z`` 1.96): unlike the
    normal approximation it stays inside [0, 1] and is honest near 0% and 100%."""
    if trials == 0:
        return (math.nan, math.nan)
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials**2)) / (1 + z * z / trials)
    return (max(0.0, centre - half), min(1.0, centre + half))


def outcomes(results: list[dict]) -> list[bool]:
    """Every episode's success, run after run, in trajectory order."""
    return [bool(e["success"]) for r in results for e in r.get("episodes", [])]


def mcnemar_p(first: list[bool], second: list[bool]) -> float:
    """Two-sided exact McNemar test of paired outcomes (the same trajectories, the same seed
    order): the binomial probability of a split of the discordant pairs at least this
    uneven if neither row were better."""
    if len(first) != len(second):
        raise ValueError(f"paired outcomes differ in number: {len(first)} and {len(second)}")
    only_first = sum(a and not b for a, b in zip(first, second, strict=True))
    only_second = sum(b and not a for a, b in zip(first, second, strict=True))
    discordant = only_first + only_second
    if discordant == 0:
        return 1.0
    tail = sum(math.comb(discordant, k) for k in range(min(only_first, only_second) + 1))
    return min(1.0, 2 * tail / 2**discordant)


def _mean_by_band(results: list[dict]) -> dict[str, float]:
    """Mean over runs of the success rate in each start-yaw band (results that have them)."""
    per_band: dict[str, list[float]] = {}
    for result in results:
        for band, stats in result.get("success_by_start_yaw", {}).items():
            if stats["success_rate"] is not None:
                per_band.setdefault(band, []).append(100 * stats["success_rate"])
    return {band: float(np.mean(rates)) for band, rates in per_band.items()}


def markdown_table(rows: list[dict]) -> str:
    lines = [
        "| model | runs | success rate (%) | final distance (cm) | per run (%) "
        "| by start yaw (%) | pooled (Wilson 95%) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        s_mean, s_std = row["success_rate_pct"]
        d_mean, d_std = row["final_distance_cm"]
        per_run = ", ".join(f"{v:.0f}" for v in row["per_run_success_pct"])
        bands = " / ".join(
            f"{band}: {rate:.0f}" for band, rate in row.get("success_by_start_yaw_pct", {}).items()
        )
        lines.append(
            f"| {row['name']} | {row['runs']} | {s_mean:.1f} +/- {s_std:.1f} | "
            f"{d_mean:.2f} +/- {d_std:.2f} | {per_run} | {bands or '-'} | "
            f"{_pooled_cell(row.get('pooled_success'))} |"
        )
    return "\n".join(lines) + "\n"


def _pooled_cell(pooled: dict | None) -> str:
    if not pooled or not pooled["episodes"]:
        return "-"
    low, high = pooled["interval_pct"]
    return f"{pooled['successes']}/{pooled['episodes']} [{low:.1f}, {high:.1f}]"
