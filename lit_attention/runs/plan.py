"""The reproduction plan: every cell of the thesis's tables and of our own, as data.

A plan file (``configs/plans/thesis.yaml``) names its datasets (DataModule data options) and
its groups: each group trains some configs on one dataset with some seeds, by ``fit`` or by
``dagger``, and tests each best checkpoint under some distractor settings. A *cell* is one
group's config and seed; it is *held* when the records (``docs/records.jsonl`` and the plan's
own run folders) have a record of it under every test setting, matched on what the report's
tables match on: the model, the training data (scene, distractors, fraction, DART noise,
target placement, DAgger or not), the seed, the test distractors and, where the group names
them, the model's arguments. ``lit-attention reproduce --plan`` trains and tests only the
cells the records do not hold, in the grid's run folders (so a killed plan resumes and nothing
is trained twice), then renders ``docs/results`` anew from the records.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from lit_attention.report.records import NEUTRAL_OVERRIDES, Record
from lit_attention.report.table_spec import ROLLOUT_SELECTED, dagger_protocol, distractor_mode
from lit_attention.report.tested import ON_VALIDATION
from lit_attention.sim.disc_insertion import EPISODE_STEPS as DISC_STEPS
from lit_attention.sim.env import EPISODE_STEPS as REACHING_STEPS
from lit_attention.sim.textures import TEXTURES

UNTESTED = "figures"  # a group's test setting for runs judged on validation figures (a DSAE)
VALIDATION = "validation"  # the validation episodes (seed 7, 50): what a choice is made on
PLAN_TEST_SETTINGS = ("dataset", "none", "scene", "random", VALIDATION, UNTESTED)
CELL_COST = "plan_cost.json"  # a finished cell's wall-clock seconds, beside its result.json
FIT_OVERHEAD = 1.6
"""A fit's wall clock over its fit clock at the kept checkpoint (the patience epochs past it,
their per-epoch rollouts, the test): measured on the plan's own cells, 1.3-2.0x."""
STEP_SECONDS = 0.02  # one rollout step on one core: a 128x96 render, physics, one act
TEST_EPISODES = 100  # a dataset's test trajectories (the thesis's)
UNMEASURED_FIT_SECONDS = 1800.0  # a model no record has timed: a guess, said to be one
SELECT_ON_ROLLOUTS = "select_on_rollouts"  # the override whose runs fill the closed-loop rows
_GROUP_KEYS = {
    "name", "tables", "data", "configs", "overrides", "seeds", "test", "fit_args", "kind",
    "dagger", "needs", "where", "train_fraction", "model_class",
}  # fmt: skip
ANY_VALUE = "*"  # a ``where`` value: the argument was given any value but None
_DAGGER_KEYS = {"rounds", "episodes", "warm_start", "beta"}


class PlanError(ValueError):
    """A plan file that cannot be read; the message names the file and the bad entry."""


@dataclass(frozen=True, eq=False)  # one cell is one object of its plan: hashed by identity
class Cell:
    """One config of a group trained with one seed, tested under each of ``settings``."""

    group: str
    config: Path
    seed: int
    settings: tuple[str, ...]
    data: dict
    tables: tuple[str, ...]
    overrides: tuple[Path, ...] = ()
    fit_args: tuple[str, ...] = ()
    kind: str = "fit"  # or "dagger"
    dagger: dict = field(default_factory=dict)
    needs: dict = field(default_factory=dict)  # fit option -> group whose checkpoint it takes
    where: dict = field(default_factory=dict)  # model arguments its records must have
    train_fraction: float = 0.8  # of the demonstrations (table 5.1's columns)
    model_class: str | None = None  # match records by class and ``where``, not by name

    @property
    def run_name(self) -> str:
        """Its run folder's name (the logger's, so a record's model): config+override."""
        return self.config.stem + "".join(f"+{o.stem}" for o in self.overrides)

    @property
    def model(self) -> str:
        """The model its records are filed under (the report's row)."""
        if any(o.stem not in NEUTRAL_OVERRIDES for o in self.overrides):
            return self.run_name  # an override of the model's own: a row of its own
        selected = any(o.stem == SELECT_ON_ROLLOUTS for o in self.overrides)
        return self.config.stem + (ROLLOUT_SELECTED if selected else "")

    @property
    def name(self) -> str:
        return f"{self.group}/{self.run_name} seed {self.seed}"

    @property
    def is_disc(self) -> bool:
        return self.data.get("task_kind") == "disc-insertion"

    def test_distractors(self, setting: str) -> str:
        """The distractor mode a test setting rolls out (``dataset``: the data's own)."""
        if setting == VALIDATION:
            return self.test_distractors("dataset") + ON_VALIDATION
        if setting != "dataset":
            return setting
        default = distractor_mode("disc_insertion" if self.is_disc else "scene1", False)
        return self.data.get("distractors", default)

    @property
    def protocol(self) -> tuple:
        """The records' training protocol (:attr:`Record.training_protocol`) of its runs."""
        kind = dagger_protocol(self.dagger) if self.kind == "dagger" else "bc"
        return (kind, float(self.data.get("expert_noise", 0.0)),
                self.data.get("target_placement", "fixed"), int(self.data.get("supersample", 1)),
                self.data.get("textures", TEXTURES[0]))  # fmt: skip

    def data_args(self) -> list[str]:
        """The fit options that point its DataModule at its dataset and training fraction."""
        options = {**self.data, "train_fraction": self.train_fraction}
        return [arg for key, value in options.items() for arg in (f"--data.{key}", str(value))]


def _fail(path: Path, message: str) -> PlanError:
    return PlanError(f"plan {path}: {message}")


def load_plan(path: str | Path) -> list[Cell]:
    """Every cell of a plan file, in its order (a group's configs, then its seeds)."""
    path = Path(path)
    if not path.is_file():
        raise PlanError(f"plan {path} does not exist")
    try:
        plan = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise _fail(path, f"not YAML ({' '.join(str(error).split())})") from None
    if not isinstance(plan, dict) or set(plan) - {"datasets", "groups"}:
        raise _fail(path, "needs 'datasets' and 'groups' and nothing else")
    datasets = plan.get("datasets") or {}
    configs_dir = path.resolve().parent.parent  # configs/plans/X.yaml -> configs/
    cells: list[Cell] = []
    names: set[str] = set()
    for index, group in enumerate(plan.get("groups") or []):
        cells += _group_cells(path, index, group, datasets, configs_dir, names)
    for cell in cells:
        for option, needed in cell.needs.items():
            if needed not in names:
                raise _fail(path, f"group {cell.group!r} needs {option} from group "
                            f"{needed!r}, which the plan does not have")  # fmt: skip
    return cells


def _group_cells(path, index, group, datasets, configs_dir, names) -> list[Cell]:
    if not isinstance(group, dict) or "name" not in group:
        raise _fail(path, f"group {index + 1} is not a mapping with a name")
    name = str(group["name"])
    unknown = set(group) - _GROUP_KEYS
    if unknown:
        raise _fail(path, f"group {name!r} has unknown key {sorted(unknown)[0]!r}; "
                    f"allowed: {', '.join(sorted(_GROUP_KEYS))}")  # fmt: skip
    if name in names:
        raise _fail(path, f"two groups are named {name!r}")
    names.add(name)
    data = group.get("data")
    if data not in datasets:
        raise _fail(path, f"group {name!r} uses dataset {data!r}, which 'datasets' lacks")
    settings = tuple(group.get("test") or ["dataset"])
    bad = [s for s in settings if s not in PLAN_TEST_SETTINGS]
    if bad:
        raise _fail(path, f"group {name!r}: unknown test setting {bad[0]!r}; choose from "
                    f"{', '.join(PLAN_TEST_SETTINGS)}")  # fmt: skip
    kind = group.get("kind", "fit")
    if kind not in ("fit", "dagger"):
        raise _fail(path, f"group {name!r}: kind {kind!r} must be fit or dagger")
    dagger = dict(group.get("dagger") or {})
    if (kind == "dagger") != bool(dagger) or set(dagger) - _DAGGER_KEYS:
        raise _fail(path, f"group {name!r}: a dagger group (and only one) takes 'dagger' with "
                    f"{', '.join(sorted(_DAGGER_KEYS))}")  # fmt: skip

    def config_path(stem: str) -> Path:
        found = configs_dir / f"{stem}.yaml"
        if not found.is_file():
            raise _fail(path, f"group {name!r}: no config {found}")
        return found

    def stack(item: str) -> tuple[Path, tuple[Path, ...]]:
        """``CONFIG`` or ``CONFIG+OVERRIDE`` (a config in configs/, another layered on it)."""
        config, *layered = str(item).split("+")
        overrides = tuple(config_path(o) for o in [*layered, *(group.get("overrides") or [])])
        if len(overrides) > 1:
            raise _fail(path, f"group {name!r}: {item}: one override at most (a grid row's)")
        return config_path(config), overrides

    seeds = [int(s) for s in group.get("seeds", [0, 1, 2])]
    return [
        Cell(
            group=name,
            config=stack(item)[0],
            seed=seed,
            settings=settings,
            data={"root": f"data/{data}", **datasets[data]},
            tables=tuple(str(t) for t in group.get("tables") or []),
            overrides=stack(item)[1],
            fit_args=tuple(str(a) for a in group.get("fit_args") or []),
            kind=kind,
            dagger=dagger,
            needs=dict(group.get("needs") or {}),
            where=dict(group.get("where") or {}),
            train_fraction=float(group.get("train_fraction", 0.8)),
            model_class=group.get("model_class"),
        )  # fmt: skip
        for item in group.get("configs") or []
        for seed in seeds
    ]


def select(cells: Sequence[Cell], only: Sequence[str] = ()) -> list[Cell]:
    """The cells of the tables named (all with none), those of the first named first, and the
    cells they need trained before them."""
    if not only:
        return list(cells)
    known = {table for cell in cells for table in cell.tables}
    unknown = [t for t in only if t not in known]
    if unknown:
        raise PlanError(f"--only {unknown[0]!r} is no table of the plan; choose from "
                        f"{', '.join(sorted(known))}")  # fmt: skip
    chosen = [c for c in cells if set(c.tables) & set(only)]
    needed = {g for c in chosen for g in c.needs.values()}
    rank = {t: i for i, t in enumerate(only)}
    ordered = sorted(chosen, key=lambda c: min(rank[t] for t in c.tables if t in rank))
    providers = [c for c in cells if c.group in needed and c not in chosen]
    result: list[Cell] = []
    for cell in ordered:  # a needed cell just before its first user
        for group in cell.needs.values():
            result += [p for p in providers + ordered if p.group == group and p not in result]
        if cell not in result:
            result.append(cell)
    return result


# --- which cells the records hold -----------------------------------------------------------
def _matches(record: Record, cell: Cell, setting: str) -> bool:
    """Whether the record is of the cell tested under ``setting`` (``figures``: a run with
    validation figures and no test, a DSAE's)."""
    scene = "disc_insertion" if cell.is_disc else cell.data.get("scene", "scene1")
    tested = (
        bool(record.figures)
        if setting == UNTESTED
        else bool(record.outcomes) and record.test_distractors == cell.test_distractors(setting)
    )
    named = (
        record.model_class == cell.model_class
        and record.model.endswith(ROLLOUT_SELECTED) == cell.model.endswith(ROLLOUT_SELECTED)
        if cell.model_class
        else record.model == cell.model
    )
    return (
        tested
        and record.perturbation is None  # a robustness cell fills no plan cell
        and named
        and record.seed == cell.seed
        and record.scene == scene
        and record.train_distractors == cell.test_distractors("dataset")
        and abs(record.train_fraction - cell.train_fraction) < 1e-9
        and record.training_protocol == cell.protocol
        and all(_given(record, k, v) for k, v in cell.where.items())
    )


def _given(record: Record, name: str, value: object) -> bool:
    """Whether the run's model had argument ``name`` set to ``value`` (:data:`ANY_VALUE`:
    to anything but None)."""
    from lit_attention.report.records import MISSING

    found = record.hyperparameter(name)
    return found not in (None, MISSING) if value == ANY_VALUE else found == value


def missing_settings(cell: Cell, records: Sequence[Record]) -> list[str]:
    """The cell's test settings that no record holds."""
    return [s for s in cell.settings if not any(_matches(r, cell, s) for r in records)]


# --- what a missing cell costs ----------------------------------------------------------------
def estimate_seconds(cell: Cell, settings: Sequence[str], records: Sequence[Record],
                     measured: dict[str, list[float]]) -> tuple[float, str]:  # fmt: skip
    """Seconds on one core for the cell's missing ``settings``, and where the figure comes
    from: the plan's own finished cells of the model, else the records' fit clocks (table
    9.6) times :data:`FIT_OVERHEAD` plus the rollouts, else a guess."""
    if measured.get(key := _cost_key(cell)):
        return _fits(cell) * float(sum(measured[key]) / len(measured[key])), "measured"
    clocks = [r.training_seconds for r in records
              if r.model.removesuffix(ROLLOUT_SELECTED) == cell.config.stem
              and (r.scene == "disc_insertion") == cell.is_disc and r.training_seconds]  # fmt: skip
    episodes = 0
    if cell.kind == "dagger":  # each round's collection and validation episodes
        episodes = int(cell.dagger["rounds"]) * (int(cell.dagger["episodes"]) + 50)
    rollouts = _rollout_seconds(cell, settings) + episodes * _steps(cell) * STEP_SECONDS
    if clocks:
        return _fits(cell) * FIT_OVERHEAD * sum(clocks) / len(clocks) + rollouts, "table 9.6"
    return _fits(cell) * UNMEASURED_FIT_SECONDS + rollouts, "guess"


def missing_cost(cell: Cell, settings, records, measured, out: Path) -> tuple[float, str]:
    """A missing cell's cost: only its tests where its run folder is still here."""
    if (run_dir(out, cell) / "result.json").is_file():
        return _rollout_seconds(cell, settings), "tests only"
    return estimate_seconds(cell, settings, records, measured)


def _steps(cell: Cell) -> int:
    return DISC_STEPS if cell.is_disc else REACHING_STEPS


def _rollout_seconds(cell: Cell, settings: Sequence[str]) -> float:
    """The test episodes of ``settings`` (100 each; none for a DSAE's figures)."""
    tests = len([s for s in settings if s != UNTESTED])
    return tests * TEST_EPISODES * _steps(cell) * STEP_SECONDS


def _cost_key(cell: Cell) -> str:
    return f"{cell.kind}:{cell.run_name}:{'disc' if cell.is_disc else 'reaching'}"


def measured_costs(out: Path, cells: Sequence[Cell]) -> dict[str, list[float]]:
    """The wall-clock seconds of every finished cell of the plan, by model and task kind."""
    found: dict[str, list[float]] = {}
    for cell in cells:
        cost = run_dir(out, cell) / CELL_COST
        if cost.is_file():
            seconds = json.loads(cost.read_text())["seconds"] / max(1, _fits(cell))
            found.setdefault(_cost_key(cell), []).append(seconds)
    return found


def _fits(cell: Cell) -> int:
    return 1 + (int(cell.dagger.get("rounds", 0)) if cell.kind == "dagger" else 0)


def run_dir(out: Path, cell: Cell) -> Path:
    """Where the cell's run lives (the grid's layout: GROUP/CONFIG+OVERRIDES/seedN)."""
    return out / cell.group / cell.run_name / f"seed{cell.seed}"
