"""Aggregate ``result.json`` files over training seeds into mean +/- std tables (the thesis
reports every number as the mean and standard deviation over three training runs)."""

from __future__ import annotations

import json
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
        "success_by_start_yaw_pct": _mean_by_band(results),
    }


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
        "| by start yaw (%) |",
        "|---|---|---|---|---|---|",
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
            f"{d_mean:.2f} +/- {d_std:.2f} | {per_run} | {bands or '-'} |"
        )
    return "\n".join(lines) + "\n"
