"""No published figure without its record: every measured figure that README.md and docs/*.md
state is one that ``lit-attention report`` renders into ``docs/results/*.md`` from
``docs/records.jsonl``.

What is scanned: README.md and every docs/*.md (not docs/results/, which is generated), with
fenced code blocks, inline code spans and README's generated block between
``<!-- report: headline -->`` and ``<!-- /report: headline -->`` left out. A run of numbers
ended by a unit counts member by member: joined by ", ", " and ", " or ", " to ", " against "
or "-" before ``%``, ``cm`` or ``px``; by " to " or "-" (a range) before "points". The figures:

- ``X +/- Y`` (with or without ``%``, ``cm`` or ``px`` after it): the string ``X +/- Y`` must
  occur in the generated text;
- a decimal percentage, ``55.0%`` (integer percentages are not scanned: most are settings,
  such as training fractions, splits, bars and thresholds);
- a decimal distance, ``13.4 cm`` or ``14.59 px``;
  for these two the number as written (``55.0``, ``14.59``) must be a number of a generated
  table cell (not of a row label, a title or a paired line);
- a margin, ``N points`` (integers too): the generated text must hold ``N points``, with the
  sign as written when the page writes one (``+13.3 points``), with either sign when it does
  not (``13.3 points`` for ``+13.3 points``);
- a p-value, ``p = X`` (or ``p < X``, ``p >= X``, ...): the generated text must hold
  ``p = X`` as written (``p = 0.017``, ``p = 4.7e-06``).

The generated text is every docs/results/*.md without its thesis rows (``| *thesis* |``) and
thesis columns (a header cell naming the thesis), so that a thesis figure there backs nothing.

Exempt:

1. Thesis figures. A figure whose (first) number is one of the thesis's figures in
   ``lit_attention/report/thesis_tables.py`` (the rows of its tables, the TABLE_9_x dicts,
   COSTS and TABLE_8_1_FIGURES; equal to the precision written, so 81.3 for 81.33) and that is
   said to be the thesis's: "thesis" on a line the figure spans, or in the header of the
   table column it stands in. Both are needed, so that a measured figure which happens to
   equal a thesis figure is still checked. A figure the thesis states elsewhere than in those
   tables (its table 9.1 rows of the recurrent families, a range in its text) carries the
   explicit marker ``(thesis)`` right after it (after the whole run and its unit:
   ``55.0-63.7% (thesis)``).
2. Settings and bench outputs, by the short allowlist ``SETTINGS`` below (each entry with its
   reason): a decimal that is a setting of a task or a test, or a bench/ script's output.

Not checked (so reviewed by hand when a page changes): integer percentages and distances,
numbers without a unit, and timings (docs/performance.md's come from the bench/ scripts).

A figure that is neither backed nor exempt fails the test, named by page, line and figure.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from lit_attention.report import thesis_tables
from lit_attention.report.tables import HEADLINE_BLOCK

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
GENERATED = sorted((ROOT / "docs" / "results").glob("*.md"))

SETTINGS = (
    # docs/performance.md: the bf16 action error printed by bench/inference.py.
    (r"bf16 actions differ from fp32 by [\d.]+-[\d.]+% of the largest", "bench/inference.py"),
    # docs/training.md: the range of the success thresholds `evaluate` reports on.
    (r"0\.5 cm to 45 cm", "the success thresholds, a setting"),
    # docs/task.md: the disc-insertion task's dimensions and success tolerance.
    (r"1\.5 cm of the\s+peg axis|peg radius 1\.5 cm|the 1\.5 cm\s+clearance", "disc task settings"),
    # docs/meta_stn.md: the distances from a bright pixel that tests/test_stn.py samples at.
    (r"a grid gradient 1\.5-2 px from a bright", "a test's setting"),
)

NUM = r"\d+(?:\.\d+)?"
SIGNED = rf"[+-]?{NUM}"
JOIN = r"(?:,\s+and\s+|,\s+|\s+and\s+|\s+or\s+|\s+to\s+|\s+against\s+|-)"
RANGE = r"(?:\s+to\s+|-)"
P_VALUE = rf"{NUM}(?:e[+-]?\d+)?"
START = r"(?<![\w.+-])"  # a number not inside a word, another number or a version
UNITS = {"percent": r"\s?%", "distance": r"\s?(?:cm|px)\b", "points": r"\s+points?\b"}
MARKER = r"(?:\s?%|\s?cm|\s?px|\s+points?)?\s*\(thesis\)"


@dataclass(frozen=True)
class Figure:
    kind: str  # "pm", "percent", "distance", "points" or "p"
    text: str  # as the page writes it, whitespace normalised
    number: str  # the (first) number, as written
    start: int  # offset in the page
    end: int
    after: int  # where its run of numbers ends: a "(thesis)" marker there covers the run


def _blank(text: str, start: int, end: int) -> str:
    """``text`` with [start, end) replaced by spaces, newlines kept (offsets and lines stay)."""
    return text[:start] + re.sub(r"[^\n]", " ", text[start:end]) + text[end:]


def scanned_text(page: str) -> str:
    """The page with what is not scanned blanked: fenced code blocks, inline code, and the
    generated headline block."""
    for pattern in (r"^```.*?^```[^\n]*$", r"`[^`\n]*`"):
        for match in reversed(list(re.finditer(pattern, page, re.M | re.S))):
            page = _blank(page, match.start(), match.end())
    start, end = HEADLINE_BLOCK
    if start in page:
        first = page.index(start)
        page = _blank(page, first, page.index(end, first) + len(end))
    return page


def _run_members(run: str, number: str, join: str):
    """The numbers of a run ("55.0, 33.0 and 18.7", "-1.0 to +1.0", "15-34"), with offsets."""
    for match in re.finditer(rf"(?:^|{join})({number})", run):
        yield match.group(1), match.start(1)


def find_figures(page: str) -> list[Figure]:
    """Every measured figure of ``page`` (already :func:`scanned_text`), in page order."""
    figures = []
    pm = rf"{START}({SIGNED})\s+\+/-\s+({NUM})"
    for match in re.finditer(pm, page):
        text = f"{match.group(1)} +/- {match.group(2)}"
        figures.append(Figure("pm", text, match.group(1), *match.span(), match.end()))
    for match in reversed(list(re.finditer(pm, page))):
        page = _blank(page, match.start(), match.end())  # its "Y%" is not a figure of its own
    p_run = rf"(?<!\w)p\s*(?:=|<=|>=|<|>|≤|≥)\s*({P_VALUE}(?:(?:,\s+|\s+and\s+){P_VALUE})*)"
    for match in re.finditer(p_run, page):
        for value in re.finditer(P_VALUE, match.group(1)):
            at = match.start(1) + value.start()
            end = at + len(value.group())
            figures.append(Figure("p", f"p = {value.group()}", value.group(), at, end, end))
    for match in reversed(list(re.finditer(p_run, page))):
        page = _blank(page, match.start(), match.end())  # nor is a p-value part of a run
    for kind, unit in UNITS.items():
        number = SIGNED if kind == "points" else NUM
        join = RANGE if kind == "points" else JOIN  # "+18.3 points with DART 0.2, +10.7 points"
        for match in re.finditer(rf"{START}({number}(?:{join}{number})*)({unit})", page):
            name = "%" if kind == "percent" else " " + match.group(2).strip()
            for written, offset in _run_members(match.group(1), number, join):
                if kind != "points" and "." not in written:
                    continue  # integer percentages and distances are not scanned
                at = match.start(1) + offset
                end = at + len(written)
                figures.append(Figure(kind, written + name, written, at, end, match.end(1)))
    return sorted(figures, key=lambda f: f.start)


def generated_text(tables: list[str]) -> str:
    """The generated pages without their thesis rows and thesis columns."""
    kept = []
    for table in tables:
        thesis_columns: set[int] = set()
        previous = ""
        for line in table.splitlines():
            is_row, header = line.startswith("|"), not previous.startswith("|")
            previous = line
            if not is_row:
                kept.append(line)
                continue
            cells = line.split("|")
            if header:
                thesis_columns = {i for i, cell in enumerate(cells) if "thesis" in cell.lower()}
            if cells[1].strip() == "*thesis*":
                continue
            kept.append("|".join(c for i, c in enumerate(cells) if i not in thesis_columns))
    return "\n".join(kept)


@lru_cache
def figure_numbers(generated: str) -> frozenset[str]:
    """The numbers of the generated text's table cells (not a row's label, not a header): what
    a page's ``55.0%`` or ``14.59 px`` must be one of ("DART 0.4" or "scale 0.5" in a label or
    a title, or the "+0.3 points" of a paired line, backs no percentage)."""
    numbers: set[str] = set()
    previous = ""
    for line in generated.splitlines():
        header, previous = not previous.startswith("|"), line
        if not line.startswith("|") or header or set(line) <= set("|-: "):
            continue
        for cell in line.split("|")[2:-1]:
            numbers.update(re.findall(r"(?<![\d.])\d+(?:\.\d+)?(?![\d.])", cell))
    return frozenset(numbers)


def _thesis_figures() -> list[float]:
    numbers = []
    for table in thesis_tables.TABLES.values():
        for row in table.rows:
            numbers += [v for v in row.thesis if v is not None]
    for table in (thesis_tables.TABLE_9_1, thesis_tables.TABLE_9_2, thesis_tables.TABLE_9_3,
                  thesis_tables.TABLE_9_4):  # fmt: skip
        for figures in table.values():
            numbers += list(figures)
    for _, training, inference, _ in thesis_tables.COSTS.values():
        numbers += [training, inference]
    for *_, meta_learned, retrained in thesis_tables.TABLE_8_1_FIGURES:
        numbers += [meta_learned, retrained]
    return [float(n) for n in numbers]


THESIS = _thesis_figures()


def is_thesis_number(written: str) -> bool:
    decimals = len(written.split(".")[1]) if "." in written else 0
    value = float(written)
    return any(abs(round(t, decimals) - value) < 1e-9 for t in THESIS)


def _lines_of(page: str, start: int, end: int) -> str:
    """The whole lines that [start, end) spans."""
    first = page.rfind("\n", 0, start) + 1
    last = page.find("\n", end)
    return page[first : len(page) if last < 0 else last]


def _column_header(page: str, at: int) -> str:
    """The header cell of the table column that offset ``at`` stands in ('' outside one)."""
    lines = page.split("\n")
    index = page.count("\n", 0, at)
    if not lines[index].startswith("|"):
        return ""
    column = page[page.rfind("\n", 0, at) + 1 : at].count("|")
    while index > 0 and lines[index - 1].startswith("|"):
        index -= 1
    header = lines[index].split("|")
    return header[column] if column < len(header) else ""


def is_thesis_figure(page: str, figure: Figure) -> bool:
    if re.match(MARKER, page[figure.after :]):
        return True
    if not is_thesis_number(figure.number):
        return False
    context = _lines_of(page, figure.start, figure.end) + _column_header(page, figure.start)
    return "thesis" in context.lower()


def is_setting(page: str, figure: Figure) -> bool:
    for pattern, _ in SETTINGS:
        for match in re.finditer(pattern, page):
            if match.start() <= figure.start and figure.end <= match.end():
                return True
    return False


def is_backed(figure: Figure, generated: str) -> bool:
    if figure.kind == "pm":
        x, y = figure.text.split(" +/- ")
        return (
            re.search(rf"{START}{re.escape(x)} \+/- {re.escape(y)}(?![\d.])", generated) is not None
        )
    if figure.kind in ("percent", "distance"):
        return figure.number in figure_numbers(generated)
    if figure.kind == "points":
        number = figure.number.lstrip("+-")
        sign = re.escape(figure.number[0]) if figure.number[0] in "+-" else "[+-]?"
        pattern = rf"(?<![\w.]){sign}{re.escape(number)} points\b"
        return re.search(pattern, generated) is not None
    return re.search(rf"\bp = {re.escape(figure.number)}(?![\d.e])", generated) is not None


def unbacked(page: str, generated: str) -> list[tuple[int, str]]:
    """(line, figure) of every figure of ``page`` that is neither backed nor exempt."""
    text = scanned_text(page)
    found = []
    for figure in find_figures(text):
        if (
            is_backed(figure, generated)
            or is_thesis_figure(text, figure)
            or is_setting(text, figure)
        ):
            continue
        found.append((text.count("\n", 0, figure.start) + 1, figure.text))
    return found


def test_every_published_figure_is_in_the_generated_tables():
    assert GENERATED and ROOT / "docs" / "drift_correction.md" in PAGES
    generated = generated_text([path.read_text() for path in GENERATED])
    assert "+/-" in generated and "points" in generated and "p = " in generated
    failures = [
        f"{page.relative_to(ROOT)}:{line}: {figure}"
        for page in PAGES
        for line, figure in unbacked(page.read_text(), generated)
    ]
    assert not failures, (
        "figures without a record behind them (quote them as docs/results/ renders them, link "
        "the generated table, or say that the cell is in the reproduction plan, "
        "configs/plans/thesis.yaml):\n" + "\n".join(failures)
    )


GENERATED_SAMPLE = """\
| model | 80% | 40% |
|---|---|---|
| Attention Coord 32x24 | 55.0 +/- 5.9 (n 3) 165/300 [49, 61] | - |
| *thesis* | 89 | 66 |

- 80%: Attention Coord 32x24 minus Full image 128x96: +13.3 points over 300 paired episodes \
(seeds 0, 1, 2), exact McNemar p = 4.7e-06 (significant at 0.05)
"""


def test_the_scanner_flags_an_unrecorded_figure_and_accepts_a_recorded_one():
    generated = generated_text([GENERATED_SAMPLE])
    page = "\n".join(
        [
            "The crop gets 55.0 +/- 5.9% and 55.0%, 13.3 points over the full image",
            "(p = 4.7e-06); the thesis reports 89.0 and 81.3%.",
            "Once it got 61.3 +/- 5.2%, 57.3%, 15.6 points, -13.3 points and p = 0.017,",
            "and 16.71 cm; 89.0% on a line that does not name its source.",
            "```",
            "99.0 +/- 1.4% inside a code block is not a claim",
            "```",
            "Settings: within 1.5 cm of the peg axis; a figure the thesis states: 14.2% (thesis).",
            "A range 2-40 points wide and 4.2 +/- 0.3 px;",
            "the thesis's own 12.1-14.2% (thesis), not in its tables.",
        ]
    )
    assert unbacked(page, generated) == [
        (3, "61.3 +/- 5.2"),
        (3, "57.3%"),
        (3, "15.6 points"),
        (3, "-13.3 points"),
        (3, "p = 0.017"),
        (4, "16.71 cm"),
        (4, "89.0%"),
        (9, "2 points"),
        (9, "40 points"),
        (9, "4.2 +/- 0.3"),
    ]


def test_thesis_rows_and_columns_back_nothing():
    generated = generated_text([GENERATED_SAMPLE])
    assert unbacked("We measured 89.0% here.", generated) == [(1, "89.0%")]  # 89 only as thesis
    headline = "| what | success | thesis |\n|---|---|---|\n| crop, DART 0.4 | 55.0 | 81.33 |\n"
    assert "81.33" not in generated_text([headline])
    assert figure_numbers(generated_text([headline])) == {"55.0"}  # the label's 0.4 backs nothing
    assert unbacked("It gets 55.0%, not 0.4%.", generated_text([headline])) == [(1, "0.4%")]
