"""``lit-attention report``: the thesis's tables rendered from ``result.json`` files.

Each cell holds the runs of its row (a model config) trained and tested as its column says,
one per training seed: the mean and standard deviation of their success rates over seeds,
the number of seeds, and all their test episodes pooled with the Wilson 95% interval; the
thesis's figure stands on the row below. A cell no run fills is shown as missing (``-``),
never filled. Where a row and the table's reference row (the full image) were evaluated on
the same test trajectories with the same seeds, an exact McNemar test on the paired episodes
says whether their difference is larger than chance; a chapter 9 table that tests the runs of
another the other way (9.2 those of 9.1 with random distractors, 9.4 those of 9.3 without)
pairs each run with itself there. Runs trained under drift correction (on
``--expert-noise`` demonstrations, or by ``dagger``: its run's final test) or with the target
placed at random get their own copy of each table, one per protocol.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lit_attention.data.writing import atomic_write_bytes
from lit_attention.report.cells import cell_records, paired_lines, retest_lines
from lit_attention.report.claims import render_claims
from lit_attention.report.costs import render_costs
from lit_attention.report.dart_choice import render_dart_choice
from lit_attention.report.headline import HEADLINE
from lit_attention.report.record_store import RECORDS_FILE, load_all, write_store
from lit_attention.report.records import Record
from lit_attention.report.robustness import ROBUSTNESS_FIGURE, ROBUSTNESS_PAGE, render_robustness
from lit_attention.report.statistics import wilson_interval
from lit_attention.report.table_spec import (
    THESIS_PROTOCOL,
    Protocol,
    Row,
    TableSpec,
)
from lit_attention.report.thesis_tables import COSTS_TABLE, REPORT_TABLES, TABLE_ALIASES, TABLES
from lit_attention.sim.textures import TEXTURES

MISSING = "-"
DART_CHOICE = "dart_choice.md"  # each family's DART level, chosen on validation episodes
CLAIMS = "claims.md"  # the thesis's central claims and their verdicts
PROJECT_ROOT = Path(__file__).resolve().parents[2]  # where the headline's pages live
HEADLINE_BLOCK = ("<!-- report: headline -->", "<!-- /report: headline -->")
"""The markers of the block that ``report --readme FILE`` replaces with the headline table."""


def format_cell(runs: list[Record], metric: str | None = None) -> str:
    """``mean +/- std (n seeds) k/N [low, high]`` in %, ``mean +/- std (n seeds)`` of a
    validation figure, or the missing mark."""
    if not runs:
        return MISSING
    if metric:
        values = np.array([r.figures[metric] for r in runs])
        return f"{values.mean():.2f} +/- {values.std():.2f} (n {len(runs)})"
    rates = np.array([100 * r.success_rate for r in runs])
    return f"{rates.mean():.1f} +/- {rates.std():.1f} (n {len(runs)}) {_pooled_cell(runs)}"


def _thesis_cell(value: float | None) -> str:
    return MISSING if value is None else f"{value:g}"


def protocol_name(protocol: Protocol) -> str:
    kind, noise, placement, supersample, textures = protocol
    data = "the thesis's demonstrations" if noise == 0 else f"DART {noise:g} demonstrations"
    data += f", target placement {placement}" if placement != "fixed" else ""
    data += f", rendered at {supersample}x and area-resized" if supersample != 1 else ""
    data += f", {textures} textures" if textures != TEXTURES[0] else ""
    if kind == "bc":
        return f"behavioural cloning on {data}"
    return kind.replace("dagger", "DAgger", 1) + f" from {data}"


def render_table(
    spec: TableSpec, records: list[Record], protocol: Protocol = THESIS_PROTOCOL
) -> str:
    """The Markdown of one table for the runs trained under ``protocol``."""
    cell = (
        f"mean +/- std of `{spec.metric}` at the kept checkpoint over seeds (n seeds)"
        if spec.metric
        else "mean +/- std of the success rate over seeds (n seeds), then all their test "
        "episodes pooled with the Wilson 95% interval"
    )
    lines = [
        f"## {spec.title} ({protocol_name(protocol)})",
        "",
        f"Each cell: {cell}; the thesis's figure on the row below. `{MISSING}`: not run.",
        "",
        "| model | " + " | ".join(c.label for c in spec.columns) + " |",
        "|---|" + "---|" * len(spec.columns),
    ]
    for row in spec.rows:
        runs = [cell_records(records, row, c, protocol, spec.metric) for c in spec.columns]
        if row.optional and not any(runs):
            continue
        cells = [format_cell(cell_runs, spec.metric) for cell_runs in runs]
        lines.append(f"| {row.label} | " + " | ".join(cells) + " |")
        lines.append("| *thesis* | " + " | ".join(_thesis_cell(v) for v in row.thesis) + " |")
    paired = paired_lines(spec, records, protocol)
    if paired:
        lines += ["", "Paired against the same test trajectories and seeds:", "", *paired]
    retested = retest_lines(spec, TABLES.get(spec.retest_of), records, protocol)
    if retested:
        lines += ["", f"The same runs against table {spec.retest_of}, from the same starts:", "",
                  *retested]  # fmt: skip
    return "\n".join(lines) + "\n"


def filled(spec: TableSpec, records: list[Record], protocol: Protocol) -> bool:
    """Whether any cell of the table has a run trained under ``protocol``."""
    return any(cell_records(records, row, column, protocol, spec.metric)
               for row in spec.rows for column in spec.columns)  # fmt: skip


def protocols(records: list[Record]) -> list[Protocol]:
    """The thesis protocol first, then every other one the records were trained under."""
    found = {r.training_protocol for r in records}
    return sorted(found | {THESIS_PROTOCOL}, key=lambda p: (p[2] != "fixed", p[3] != 1, p))


def render_headline(records: list[Record], base: Path = PROJECT_ROOT) -> str:
    """The headline table: per :data:`HEADLINE` row, the mean success over seeds with each
    seed's, the pooled episodes with their Wilson interval, the thesis's figure and the page
    that discusses it (linked relative to ``base``, the folder the table is read from); the
    rows no record fills are named below it, never filled."""
    lines = [
        "| what | success (%): mean (per seed) | pooled, Wilson 95% | thesis | page |",
        "|---|---|---|---|---|",
    ]
    unfilled = []
    for item in HEADLINE:
        row = Row(item.model, item.label, ())
        runs = cell_records(records, row, item.column, item.protocol)
        link = os.path.relpath(PROJECT_ROOT / item.page, base.resolve())
        page = f"[{Path(item.page).stem.replace('_', ' ')}]({link})"
        if not runs:
            unfilled.append(f"{item.label} ({page})")
            continue
        lines.append(f"| {item.label} | {_seeds_cell(runs)} | {_pooled_cell(runs)} | "
                     f"{_thesis_cell(item.thesis)} | {page} |")  # fmt: skip
    if unfilled:
        lines += ["", "No record yet (cells of the reproduction plan: `lit-attention reproduce "
                  "--plan configs/plans/thesis.yaml --dry-run` lists what is missing): "
                  + "; ".join(unfilled) + "."]  # fmt: skip
    return "\n".join(lines) + "\n"


def _seeds_cell(runs: list[Record]) -> str:
    if not runs:
        return MISSING
    rates = [100 * r.success_rate for r in runs]
    if len(runs) == 1:
        return f"{rates[0]:.0f} (seed {runs[0].seed})"
    return f"{np.mean(rates):.1f} (" + ", ".join(f"{rate:.0f}" for rate in rates) + ")"


def _pooled_cell(runs: list[Record]) -> str:
    if not runs:
        return MISSING
    wins, episodes = sum(sum(r.outcomes) for r in runs), sum(len(r.outcomes) for r in runs)
    low, high = wilson_interval(wins, episodes)
    return f"{wins}/{episodes} [{100 * low:.0f}, {100 * high:.0f}]"


def replace_block(text: str, block: str, markers: tuple[str, str], name: str) -> str:
    """``text`` with what stands between its two ``markers`` lines replaced by ``block``."""
    start, end = markers
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise ValueError(f"{name} needs one {start} line and one {end} line after it")
    head, rest = text.split(start)
    return head + start + "\n" + block + end + rest.split(end, 1)[1]


def write_report(
    paths: list[Path],
    out: Path,
    tables: list[str] | None = None,
    data_root: Path | None = None,
    log: Callable[[str], None] = print,
    readme: Path | None = None,
) -> list[Path]:
    """Render ``tables`` (default: all) from the results and record stores in ``paths`` into
    ``out``: a Markdown file per table, the headline, an index and the store of every record
    read (:mod:`.record_store`); with ``readme``, the headline also replaces that file's
    :data:`HEADLINE_BLOCK`. Returns the files written."""
    keys = list(dict.fromkeys(TABLE_ALIASES.get(k, k) for k in tables or REPORT_TABLES))
    unknown = [k for k in keys if k not in REPORT_TABLES]
    if unknown:
        raise ValueError(f"unknown table {unknown[0]!r}; choose from {', '.join(REPORT_TABLES)}")
    if readme is not None and not readme.is_file():
        raise ValueError(f"--readme {readme} does not exist")
    records, skipped = load_all(paths, data_root)
    if not records:
        raise ValueError(
            f"no evaluation results below {', '.join(map(str, paths))} (result.json files "
            "written by fit, reproduce, dagger or evaluate, with the run's config.yaml beside, "
            f"or a report's {RECORDS_FILE})"
        )
    readme_text = None  # the README's new text, made before anything is written
    if readme is not None:
        block = render_headline(records, readme.parent)
        readme_text = replace_block(readme.read_text(), block, HEADLINE_BLOCK, str(readme))
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for key in (k for k in keys if k in TABLES):
        stem = f"table_{key.replace('.', '_')}"
        sections = []
        for index, protocol in enumerate(protocols(records)):
            if index and not filled(TABLES[key], records, protocol):
                continue  # a copy per protocol that trained some row of this table
            text = render_table(TABLES[key], records, protocol)
            figures = _figures(TABLES[key], records, protocol, out / f"{stem}_{index}")
            sections.append(text + "".join(f"\n![{p.stem}]({p.name})\n" for p in figures))
            written += figures
        path = out / f"{stem}.md"
        atomic_write_bytes(path, "\n".join(sections).encode())
        written.append(path)
    headline = out / "headline.md"
    atomic_write_bytes(headline, f"## Headline results\n\n{render_headline(records, out)}".encode())
    written.append(headline)
    if readme_text is not None:
        atomic_write_bytes(readme, readme_text.encode())
        written.append(readme)
    if COSTS_TABLE in keys:
        atomic_write_bytes(out / "table_9_6.md", render_costs(records).encode())
        written.append(out / "table_9_6.md")
    page, heatmap = render_robustness(records)
    atomic_write_bytes(out / ROBUSTNESS_PAGE, page.encode())
    if heatmap is not None:
        atomic_write_bytes(out / ROBUSTNESS_FIGURE, heatmap)
        written.append(out / ROBUSTNESS_FIGURE)
    atomic_write_bytes(out / DART_CHOICE, render_dart_choice(records).encode())
    atomic_write_bytes(out / CLAIMS, render_claims(records).encode())
    written += [out / DART_CHOICE, out / CLAIMS, out / ROBUSTNESS_PAGE]
    atomic_write_bytes(out / "index.md", _index(keys, records, skipped).encode())
    write_store(out / RECORDS_FILE, records)
    written += [out / "index.md", out / RECORDS_FILE]
    log(f"read {len(records)} results ({len(skipped)} skipped); wrote {len(written)} files "
        f"to {out}")  # fmt: skip
    return written


def _figures(spec: TableSpec, records: list[Record], protocol: Protocol, stem: Path) -> list[Path]:
    """The threshold curves of every filled column and, over training fractions, the success
    curve (table 5.1), as PNG files beside the table."""
    from lit_attention.report.table_figures import fraction_figure, threshold_figure

    if spec.metric:  # the curves are of test episodes
        return []
    cells = {(row.label, column.label): cell_records(records, row, column, protocol)
             for row in spec.rows for column in spec.columns}  # fmt: skip
    title = f"{spec.title.split(':')[0]} ({protocol_name(protocol)})"
    drawn = [threshold_figure(spec, cells, title, stem.with_name(stem.name + "_thresholds.png"))]
    if len({c.train_fraction for c in spec.columns}) > 1:
        drawn.append(fraction_figure(spec, cells, title, stem.with_name(stem.name + "_data.png")))
    return [path for path in drawn if path is not None]


def _index(keys: list[str], records: list[Record], skipped: list[Path]) -> str:
    lines = ["# Results", "", f"Generated by `lit-attention report` from {len(records)} "
             "evaluations.", ""]  # fmt: skip
    lines += ["- [Headline results](headline.md)"]
    lines += [f"- [{TABLES[k].title}](table_{k.replace('.', '_')}.md)" for k in keys if k in TABLES]
    if COSTS_TABLE in keys:
        lines.append("- [Table 9.6: training time, inference time and parameters](table_9_6.md)")
    lines.append(f"- [The DART level of each family, chosen on validation]({DART_CHOICE})")
    lines.append(f"- [The thesis's central claims, decided from the records]({CLAIMS})")
    lines.append(f"- [Robustness: each run under every perturbation]({ROBUSTNESS_PAGE})")
    if skipped:
        lines += ["", "Not read (no run description or training dataset found):", ""]
        lines += [f"- `{path}`" for path in skipped]
    suite = [r for r in records if r.perturbation is None]  # robustness cells: their own page
    unplaced = _in_no_cell([TABLES[k] for k in keys if k in TABLES], suite)
    if unplaced:
        lines += ["", "Read but in no table's cell (no row of their model in these tables, or "
                  "another result of the same cell and seed came first):", ""]  # fmt: skip
        lines += [f"- `{r.path}` ({r.model}, seed {r.seed})" for r in unplaced]
    return "\n".join(lines) + "\n"


def _in_no_cell(specs: list[TableSpec], records: list[Record]) -> list[Record]:
    placed = {id(run) for spec in specs for protocol in protocols(records)
              for row in spec.rows for column in spec.columns
              for run in cell_records(records, row, column, protocol, spec.metric)}  # fmt: skip
    return [r for r in records if id(r) not in placed]
