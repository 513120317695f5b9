"""What a ``result.json`` measured, read back for the reports: which model, trained on what,
tested how, with every test trajectory's outcome (or, for a run without closed-loop
evaluation such as a DSAE, the validation figures of its best checkpoint).

A result says what it tested; what it was trained on comes from its ``training`` section
(written since the reports exist) or, for older results, from the run's ``config.yaml`` beside
it and the training dataset's manifest. A DAgger run's ``result.json`` names its configs and
seed in its ``rounds.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from lit_attention.common.checkpoints import init_kwargs, read_checkpoint
from lit_attention.report.table_spec import ROLLOUT_SELECTED, Protocol, dagger_protocol
from lit_attention.report.tested import condition_of, episodes_key, perturbed
from lit_attention.sim.textures import TEXTURES

RESULT_GLOBS = ("result.json", "result_*.json")  # not a grid's results.json summary
ROLLOUT_METRICS = "val_rollout/"  # what the rollout callback logs on the validation episodes


NEUTRAL_OVERRIDES = ("rollouts_after_fit_only", "select_on_rollouts")
"""The shipped overrides (``configs/overrides/``): they change when the rollouts run and which
checkpoint is kept (a closed-loop kept one goes to its model's own row), not the model."""


FEWEST_EPOCHS = 100  # a fit capped below is a shortened one (the configs cap at 150-300)

MISSING = object()
"""What :meth:`Record.hyperparameter` returns for an argument the run was not given."""


@dataclass(frozen=True)
class Record:
    """One evaluation: its model (the config's name), seed, training and test settings."""

    path: Path
    model: str
    seed: int | None
    scene: str
    train_distractors: str
    test_distractors: str
    train_fraction: float
    expert_noise: float
    target_placement: str
    protocol: str  # "bc" (a fit) or "dagger" (with its variant: "dagger, warm start, beta 0.5")
    trajectories: str  # identifies the test episodes: records with equal ones can be paired
    outcomes: tuple[bool, ...]
    final_distances: tuple[float, ...] = ()  # m, per episode (for threshold curves)
    parameters: int | None = None
    inference_ms: float | None = None
    training_seconds: float | None = None
    figures: dict[str, float] = field(default_factory=dict)  # validation figures (a DSAE's)
    hyperparameters: dict = field(default_factory=dict)  # the model's init_args, as configured
    model_class: str | None = None  # the configured class_path
    supersample: int = 1  # the training images' render oversampling (`generate --supersample`)
    textures: str = TEXTURES[0]  # how the training scene was textured (`generate --textures`)
    device: str | None = None  # what the fit computed on (None: trained before it was kept)
    precision: str | None = None  # the fit's Lightning precision (None: likewise)
    demos: int | None = None  # the training dataset's demonstrations (None: not recorded)
    max_epochs: int | None = None  # the fit's epoch cap (None: not recorded)
    perturbation: str | None = None  # "FACTOR STRENGTH" of a robustness cell (sim.perturb)
    grounding: dict | None = None  # where the policy looked (eval.grounding), when measured

    @property
    def reduced(self) -> bool:
        """A smoke run: trained on fewer demonstrations than its task's datasets have or
        capped below :data:`FEWEST_EPOCHS`; it fills no table's cell (``index.md`` lists it)."""
        from lit_attention.data.config import default_demos

        kind = "disc-insertion" if self.scene == "disc_insertion" else "reaching"
        few = self.demos is not None and self.demos < default_demos(kind)
        return few or (self.max_epochs is not None and self.max_epochs < FEWEST_EPOCHS)

    def hyperparameter(self, name: str) -> object:
        """A model argument of the run, ``MISSING`` where it has none; a dotted name reaches
        into a nested one (``stn.scale``)."""
        value: object = self.hyperparameters
        for part in name.split("."):
            if not isinstance(value, dict) or part not in value:
                return MISSING
            value = value[part]
        return value

    @property
    def training_protocol(self) -> Protocol:
        """How its training data came: fit or DAgger variant, DART noise, target placement,
        render supersampling, textures."""
        return (self.protocol, self.expert_noise, self.target_placement, self.supersample,
                self.textures)  # fmt: skip

    @property
    def success_rate(self) -> float:
        """Of the test episodes; NaN for a run without closed-loop evaluation."""
        return sum(self.outcomes) / len(self.outcomes) if self.outcomes else math.nan


def find_results(paths: list[Path]) -> list[Path]:
    """Every ``result.json`` and ``result_*.json`` file named or below a named folder."""
    found: set[Path] = set()
    for path in paths:
        if path.is_dir():
            found.update(p for glob in RESULT_GLOBS for p in path.rglob(glob) if p.is_file())
        elif path.is_file():
            found.add(path)
        else:
            raise ValueError(f"no results at {path}: name result.json files or their folders")
    return sorted(found)


def read_record(path: Path, data_root: Path | None = None) -> Record | None:
    """The record of one result file, or ``None`` when it is not an evaluation (a sweep's
    study file, a result without episodes) or its training cannot be told; a file that is
    none of these (a broken result or config beside it) is refused in one line naming it."""
    try:
        return _read_record(path, data_root)
    except (KeyError, TypeError, ValueError, yaml.YAMLError) as error:
        reason = " ".join(f"{type(error).__name__}: {error}".split())  # one line, YAML's too
        raise ValueError(f"{path} is not a result report can read ({reason})") from None


def _read_record(path: Path, data_root: Path | None) -> Record | None:
    result = json.loads(path.read_text())
    if not isinstance(result, dict) or not ({"episodes", "figures"} & set(result)):
        return None
    run = _run_description(path, result)
    training = result.get("training") or _training_from_manifest(path, result, run, data_root)
    if run is None or training is None:
        return None
    run["model"] = _selection_row(run["model"], training, run.get("kept_on_rollouts", False))
    generator = training["generator"]
    tested = _tested_generator(path, result, training, data_root)
    if tested is None:
        return None
    test_distractors, fresh = condition_of(result, tested, generator)
    episodes = result.get("episodes", [])
    return Record(
        path=path,
        model=run["model"],
        seed=run["seed"],
        scene=generator["scene"],
        train_distractors=generator["distractors"],
        test_distractors=test_distractors,
        train_fraction=float(training.get("train_fraction") or run.get("train_fraction") or 0.8),
        expert_noise=float(generator.get("expert_noise", 0.0)),
        target_placement=generator.get("target_placement", "fixed"),
        protocol=run["protocol"],
        trajectories=episodes_key(result, tested["scene"], test_distractors + fresh),
        outcomes=tuple(bool(e["success"]) for e in episodes),
        final_distances=tuple(float(e.get("final_distance", "nan")) for e in episodes),
        parameters=result.get("parameters"),
        inference_ms=result.get("inference_ms"),
        training_seconds=result.get("training_seconds"),
        figures=dict(result.get("figures") or {}),
        hyperparameters=run.get("hyperparameters", {}),
        model_class=run.get("model_class"),
        supersample=int(generator.get("supersample", 1)),
        textures=generator.get("textures", TEXTURES[0]),
        device=training.get("device"),
        precision=training.get("precision"),
        demos=generator.get("demos"),
        max_epochs=run.get("max_epochs"),
        perturbation=perturbed(result),
        grounding=result.get("grounding"),
    )


def _tested_generator(
    path: Path, result: dict, training: dict, data_root: Path | None
) -> dict | None:
    """The generator options of the dataset the result tested on: as it records them, the
    training dataset's where it tested on that, else from the tested dataset's manifest;
    ``None`` where that is not here to ask."""
    if "tested_on" in result:
        return result["tested_on"]["generator"]
    if result.get("data") == training.get("data", result.get("data")):
        return training["generator"]
    manifest = _find_manifest(Path(result["data"]), path, data_root)
    return json.loads(manifest.read_text())["generator"] if manifest else None


def _run_description(path: Path, result: dict) -> dict | None:
    """Model, seed and protocol from the run's ``config.yaml`` (a fit or a grid cell; for a
    result ``evaluate`` wrote elsewhere, the one of its checkpoint's run folder) or its
    ``rounds.json`` (DAgger)."""
    rounds = path.parent / "rounds.json"
    if "rounds" in result and rounds.is_file():
        run, definition = _dagger_description(rounds)
        return {**run, "protocol": dagger_protocol(definition)}
    config_path = path.parent / "config.yaml"
    dagger_rounds = path.parent.parent.parent / "rounds.json"
    if path.parent.parent.name == "rounds" and dagger_rounds.is_file():
        # An evaluation of one DAgger round's fit: round 0 is a fit on the base dataset as
        # ``fit`` does it; a later round's data is an aggregated version, no protocol of ours.
        if path.parent.name != "round_0":
            return None
        return {**_dagger_description(dagger_rounds)[0], "protocol": "bc"}
    checkpoint = None if config_path.is_file() else _result_checkpoint(path, result)
    if checkpoint is not None:  # `evaluate --out` elsewhere: the checkpoint's own run folder
        config_path = checkpoint.parent.parent / "config.yaml"
    if not config_path.is_file():
        return None
    config = yaml.safe_load(config_path.read_text())
    logger = (config.get("trainer") or {}).get("logger") or {}
    name = (logger.get("init_args") or {}).get("name") if isinstance(logger, dict) else None
    if not name:
        return None
    data = (config.get("data") or {}).get("init_args") or {}
    model, _, override = str(name).partition("+")  # a grid cell's name: config+override
    if override and override not in NEUTRAL_OVERRIDES:
        model = str(name)  # an override of the model's own: a row of its own, in no table
    return {
        "model": model,
        "max_epochs": (config.get("trainer") or {}).get("max_epochs"),
        "kept_on_rollouts": _kept_on_rollouts(config) or model.endswith(ROLLOUT_SELECTED),
        "seed": config.get("seed_everything"),
        "protocol": "bc",
        "train_fraction": data.get("train_fraction", 0.8),
        "hyperparameters": {
            **((config.get("model") or {}).get("init_args") or {}),
            **_inherited_hyperparameters(path, result),
        },
        "model_class": (config.get("model") or {}).get("class_path"),
    }


def _selection_row(model: str, training: dict, configured: bool) -> str:
    """The model's row by how its checkpoint was kept: the closed-loop row for a checkpoint
    kept on a rollout figure, as its result says (``training.kept_on``, written since
    evaluations record it) or else as the run's config says."""
    model = model.removesuffix(ROLLOUT_SELECTED)
    rollouts = (
        str(training["kept_on"] or "").startswith(ROLLOUT_METRICS)
        if "kept_on" in training
        else configured
    )
    return model + ROLLOUT_SELECTED if rollouts else model


def _kept_on_rollouts(config: dict) -> bool:
    """Whether the run kept its checkpoint on a closed-loop figure (``val_rollout/...``, as
    ``configs/overrides/select_on_rollouts.yaml`` does), not on ``val/loss``."""
    callbacks = (config.get("trainer") or {}).get("callbacks") or []
    checkpoints = [c for c in callbacks if isinstance(c, dict)
                   and str(c.get("class_path", "")).endswith("ModelCheckpoint")]  # fmt: skip
    monitors = [str((c.get("init_args") or {}).get("monitor") or "") for c in checkpoints]
    return any(m.startswith(ROLLOUT_METRICS) for m in monitors)


def _dagger_description(rounds: Path) -> tuple[dict, dict]:
    """A DAgger run's model (its first config's name) and, from its round 0 fit's resolved
    config, the seed it trained with, the model's class and arguments and whether its fits
    kept their checkpoints on rollouts; then its definition."""
    definition = json.loads(rounds.read_text())["definition"]
    fit_config = rounds.parent / "rounds" / "round_0" / "config.yaml"
    config = (yaml.safe_load(fit_config.read_text()) or {}) if fit_config.is_file() else {}
    model = config.get("model") or {}
    run = {
        "model": Path(definition["configs"][0]).stem,
        "seed": config.get("seed_everything", _seed_argument(definition["fit_args"])),
        "kept_on_rollouts": _kept_on_rollouts(config),
        "hyperparameters": model.get("init_args") or {},
        "model_class": model.get("class_path"),
    }
    return run, definition


def _seed_argument(args: list[str]) -> int | None:
    """``--seed_everything N`` or ``--seed_everything=N`` among fit arguments."""
    for index, arg in enumerate(args):
        if arg == "--seed_everything" and index + 1 < len(args):
            return int(args[index + 1])
        if arg.startswith("--seed_everything="):
            return int(arg.split("=", 1)[1])
    return None


INHERITED = ("stn",)
"""Hyperparameters a model takes from the checkpoint it builds on rather than from its config
(MetaSTN's retraining stage: the transformer's, scale included). ``hparams.yaml`` holds them
only for a resumed fit; otherwise they are read from the result's own checkpoint."""


def _inherited_hyperparameters(path: Path, result: dict) -> dict:
    hparams = path.parent / "hparams.yaml"
    saved = (yaml.safe_load(hparams.read_text()) or {}) if hparams.is_file() else {}
    found = {key: saved[key] for key in INHERITED if isinstance(saved.get(key), dict)}
    if hparams.is_file() and all(key in found or key not in saved for key in INHERITED):
        return found  # nothing inherited, or all of it already in hparams.yaml
    checkpoint = _result_checkpoint(path, result)
    recorded = init_kwargs(read_checkpoint(checkpoint)) if checkpoint else {}
    return found | {key: recorded[key] for key in INHERITED if isinstance(recorded.get(key), dict)}


def _named_places(named: Path, path: Path) -> list[Path]:
    """Where a path that the result at ``path`` names may be: under each folder above it (the
    run was started from one of them), then as it stands."""
    return [base / named for base in path.parents] + [named]


def _result_checkpoint(path: Path, result: dict) -> Path | None:
    """The checkpoint a result evaluated, where it names it or, moved with its run, beside
    the result."""
    if not result.get("checkpoint"):
        return None
    named = Path(result["checkpoint"])
    candidates = _named_places(named, path) + [path.parent / "checkpoints" / named.name]
    return next((candidate for candidate in candidates if candidate.is_file()), None)


def _training_from_manifest(
    path: Path, result: dict, run: dict | None, data_root: Path | None
) -> dict | None:
    """The training dataset's generator options, read from its manifest (older results)."""
    if run is None:
        return None
    manifest = _find_manifest(Path(result["data"]), path, data_root)
    if manifest is None:
        return None
    generator = json.loads(manifest.read_text())["generator"]
    return {"generator": generator, "train_fraction": run.get("train_fraction", 0.8)}


def _find_manifest(root: Path, path: Path, data_root: Path | None) -> Path | None:
    """A dataset's manifest, where the result at ``path`` names it (``root``): under
    ``data_root``, under a folder above the result (a grid run from there) or as it stands."""
    for candidate in ([data_root / root] if data_root else []) + _named_places(root, path):
        if (candidate / "manifest.json").is_file():
            return candidate / "manifest.json"
    return None


def load_records(
    paths: list[Path], data_root: Path | None = None
) -> tuple[list[Record], list[Path]]:
    """The records of every result below ``paths``, and the results that could not be read
    as one (no run description, or a training dataset that is not there)."""
    records, skipped = [], []
    for path in find_results(paths):
        record = read_record(path, data_root)
        (records.append(record) if record else skipped.append(path))
    return records, skipped
