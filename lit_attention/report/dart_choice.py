"""Which DART level each family trains best on, chosen on the validation episodes.

Every family's DART runs (``generate --expert-noise``) at each of :data:`DART_LEVELS` are
evaluated on the validation episodes (``reproduce --plan``'s ``validation`` setting: seed 7,
50 episodes, never the test trajectories); the level whose runs succeed most there, pooled
over seeds, is the family's (a tie goes to the lower noise). The test figures play no part.
"""

from __future__ import annotations

from collections import defaultdict

from lit_attention.report.records import Record
from lit_attention.report.statistics import wilson_interval
from lit_attention.report.tested import ON_VALIDATION

DART_LEVELS = (0.2, 0.4, 0.6)  # the levels a family's DART level is chosen among


def validation_tallies(records: list[Record]) -> dict[tuple[str, str], dict[float, list[int]]]:
    """(scene, model) -> DART level -> [successes, episodes] on the validation episodes,
    pooled over the seeds of the family's plain fits (the first record of each seed)."""
    tallies: dict = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    seen = set()
    for record in records:
        key = (record.scene, record.model, record.expert_noise, record.seed)
        if (
            record.protocol == "bc"
            and record.target_placement == "fixed"
            and record.expert_noise in DART_LEVELS
            and record.test_distractors.endswith(ON_VALIDATION)
            and key not in seen
        ):
            seen.add(key)
            tally = tallies[(record.scene, record.model)][record.expert_noise]
            tally[0] += sum(record.outcomes)
            tally[1] += len(record.outcomes)
    return tallies


def dart_choices(records: list[Record]) -> dict[tuple[str, str], float]:
    """(scene, model) -> the DART level validation chose, where every level was validated."""
    choices = {}
    for family, levels in validation_tallies(records).items():
        if all(levels.get(level, [0, 0])[1] for level in DART_LEVELS):
            choices[family] = max(DART_LEVELS, key=lambda lv: (levels[lv][0] / levels[lv][1], -lv))
    return choices


def render_dart_choice(records: list[Record]) -> str:
    """The Markdown of the choice: per family, each level's validation success and the pick."""
    lines = [
        "## The DART level of each family, chosen on the validation episodes",
        "",
        "Each family's DART runs evaluated on the validation episodes (seed 7, 50 a run, "
        "pooled over seeds, with the Wilson 95% interval); the level with the highest success "
        "is chosen (a tie: the lower noise). The test trajectories play no part.",
        "",
        "| scene | model | " + " | ".join(f"DART {lv:g}" for lv in DART_LEVELS) + " | chosen |",
        "|---|---|" + "---|" * (len(DART_LEVELS) + 1),
    ]
    choices = dart_choices(records)
    for (scene, model), levels in sorted(validation_tallies(records).items()):
        cells = []
        for level in DART_LEVELS:
            wins, episodes = levels.get(level, [0, 0])
            if not episodes:
                cells.append("-")
                continue
            low, high = wilson_interval(wins, episodes)
            cells.append(f"{100 * wins / episodes:.1f} ({wins}/{episodes} [{100 * low:.0f}, "
                         f"{100 * high:.0f}])")  # fmt: skip
        chosen = choices.get((scene, model))
        pick = "-" if chosen is None else f"DART {chosen:g}"
        lines.append(f"| {scene} | {model} | " + " | ".join(cells) + f" | {pick} |")
    if len(lines) == 6:
        lines.append("| - | - | " + " | ".join("-" for _ in DART_LEVELS) + " | - |")
    return "\n".join(lines) + "\n"
