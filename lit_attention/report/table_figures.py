"""The report's figures: success against the distance threshold (thesis fig. 5.4) per table
column, 0.5 to 45 cm with the pooled episodes' Wilson 95% band, and success against the
fraction of data trained on (table 5.1), each row's markers dodged so none hides another."""

from __future__ import annotations

import io
import textwrap
from pathlib import Path

import numpy as np

from lit_attention.data.writing import atomic_write_bytes
from lit_attention.report.records import Record
from lit_attention.report.statistics import wilson_interval
from lit_attention.report.table_spec import TableSpec

THRESHOLDS_CM = np.arange(0.5, 45.01, 0.5)  # the success-vs-threshold curve's 0.5..45 cm
DODGE = 0.4  # percent of data between rows' markers at one fraction, so none hides another
LEGEND_WIDTH = 34  # characters a legend line holds inside a 4-inch panel at small size


def _figure(panels: int):
    import matplotlib

    matplotlib.use("Agg")  # files only, never a window
    from matplotlib.figure import Figure

    figure = Figure(figsize=(4 * panels, 3.4), layout="constrained")
    return figure, figure.subplots(1, panels, squeeze=False)[0]


def threshold_figure(spec: TableSpec, cells: dict, title: str, out: Path) -> Path | None:
    """Success rate (%) against the final-distance threshold, one panel per column that has
    runs, one line per row (the mean over its seeds); ``cells[(row, column)]`` are the runs."""
    columns = [c for c in spec.columns if any(cells.get((r.label, c.label)) for r in spec.rows)]
    if not columns:
        return None
    figure, axes = _figure(len(columns))
    for axis, column in zip(axes, columns, strict=True):
        for row in spec.rows:
            runs: list[Record] = cells.get((row.label, column.label), [])
            if runs:
                curves = [[100 * np.mean(np.array(r.final_distances) * 100 < t)
                           for t in THRESHOLDS_CM] for r in runs]  # fmt: skip
                label = textwrap.fill(
                    f"{row.label} (n {len(runs)})", LEGEND_WIDTH, break_on_hyphens=False
                )
                (line,) = axis.plot(THRESHOLDS_CM, np.mean(curves, axis=0), label=label)
                low, high = _pooled_interval(runs)
                axis.fill_between(THRESHOLDS_CM, low, high, color=line.get_color(), alpha=0.15,
                                  linewidth=0)  # fmt: skip
        axis.set(title=column.label, xlabel="threshold (cm)", ylabel="success (%)", ylim=(0, 100))
        axis.legend(fontsize="small")
    figure.suptitle(textwrap.fill(title, 40 * len(columns)), fontsize="small")
    return _save(figure, out)


def fraction_figure(spec: TableSpec, cells: dict, title: str, out: Path) -> Path | None:
    """Success rate (%) against the fraction of training data, mean +/- std over seeds."""
    figure, (axis,) = _figure(1)
    drawn = False
    for index, row in enumerate(spec.rows):
        points = [(c.train_fraction, [100 * r.success_rate for r in cells[(row.label, c.label)]])
                  for c in spec.columns if cells.get((row.label, c.label))]  # fmt: skip
        if points:
            dodge = DODGE * (index - (len(spec.rows) - 1) / 2)
            x = [100 * f + dodge for f, _ in points]
            bars = axis.errorbar(x, [np.mean(v) for _, v in points],
                                 yerr=[np.std(v) for _, v in points], marker="o", capsize=3,
                                 label=row.label)  # fmt: skip
            thesis = [(100 * c.train_fraction, v) for c, v in zip(spec.columns, row.thesis,
                      strict=True) if v is not None]  # fmt: skip
            axis.plot(*zip(*thesis, strict=True), ls=":", color=bars[0].get_color())
            drawn = True
    if not drawn:
        return None
    axis.set(xlabel="training data (%)", ylabel="success (%)", ylim=(0, 100))
    axis.set_title(textwrap.fill(title, 50), fontsize="small")
    axis.legend(fontsize="small", title="dotted: the thesis")
    return _save(figure, out)


def _pooled_interval(runs: list[Record]) -> tuple[np.ndarray, np.ndarray]:
    """The Wilson 95% interval (%) of the pooled episodes' success at each threshold."""
    distances = np.concatenate([np.array(r.final_distances) * 100 for r in runs])
    bounds = [wilson_interval(int(np.sum(distances < t)), len(distances)) for t in THRESHOLDS_CM]
    low, high = np.array(bounds).T
    return 100 * low, 100 * high


def _save(figure, out: Path) -> Path:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    atomic_write_bytes(out, buffer.getvalue())  # never a half-written figure
    return out
