"""DAgger with the analytic expert (``lit-attention dagger``), read top to bottom.

Round 0 trains the config on its dataset exactly as ``fit`` does. Every later round ``r``:

1. rolls out round ``r - 1``'s best checkpoint on ``episodes`` fresh start offsets (episodes
   ``(r - 1) E .. r E - 1`` of ``seed``, which is kept apart from the dataset's demonstration
   and test seeds and from the validation episodes' seed), executing the expert's action
   instead of the policy's with probability ``beta ** r`` at each step;
2. labels every visited frame with the expert's action at that camera pose, and writes a new
   dataset version, ``OUT/data/round_r``: the previous version plus one demonstration per
   rollout, added to the training block only (:mod:`lit_attention.data.aggregate`);
3. retrains on it, from scratch (or, with ``warm_start``, from the previous round's weights).

After each round its best checkpoint is rolled out on validation episodes (their own seed), and
a row (expert-labelled frames so far, validation-episode success, ``val/loss``) goes to the
console, to TensorBoard (``OUT/rounds``) and to ``OUT/rounds.json``, written atomically. The
test trajectories are evaluated once, after the last round (``OUT/result.json``). A killed run
resumes where it was: finished rounds are skipped, a dataset version is rewritten from its
deterministic rollouts, and a fit resumes from its ``last.ckpt``.

Fits run in this process, through the same LightningCLI as ``fit`` (as the sweeps' trials
do): DAgger needs the fitted trainer (its best checkpoint and score) and the model object (a
warm start loads the previous round's weights into it), and the closed-loop evaluation of the
test trajectories that ``fit`` runs after training must not run in the intermediate rounds.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from callbacks.rollout import RolloutEvaluation
from lit_attention.common.checkpoints import read_checkpoint
from lit_attention.data.aggregate import aggregate
from lit_attention.data.cache import Dataset, open_dataset
from lit_attention.data.writing import atomic_write_bytes, atomic_write_json
from lit_attention.eval.episodes import (
    VALIDATION_SEED,
    check_seed_apart,
    draw_episodes,
)
from lit_attention.eval.progress import episode_bar
from lit_attention.eval.relabel import DAGGER_SEED, VALIDATION_EPISODES, collect
from lit_attention.models.base import policy_from_checkpoint
from lit_attention.report.summaries import dagger_round_line, dagger_rounds_table, test_line
from lit_attention.runs.evaluation import RESULT, evaluate_checkpoint, evaluate_on_validation
from lit_attention.runs.training import build_fit, run_folder_args

ROUNDS = "rounds.json"
ROUNDS_TABLE = "rounds.md"  # the same rounds as a Markdown table


class DaggerError(ValueError):
    """A DAgger run that cannot go on as asked; the message says why in one line."""


@dataclass(frozen=True)
class DaggerConfig:
    """Everything that decides what a DAgger run trains (``rounds.json`` records it)."""

    configs: tuple[str, ...]
    rounds: int
    episodes: int
    beta: float = 0.0
    warm_start: bool = False
    seed: int = DAGGER_SEED
    val_episodes: int = VALIDATION_EPISODES
    fit_args: tuple[str, ...] = field(default_factory=tuple)

    def validate(self) -> None:
        if self.rounds < 1:
            raise DaggerError(f"--rounds must be at least 1, got {self.rounds}")
        if self.episodes < 1:
            raise DaggerError(f"--episodes must be at least 1, got {self.episodes}")
        if not 0.0 <= self.beta <= 1.0:
            raise DaggerError(f"--beta must be in 0..1, got {self.beta}")
        if self.val_episodes < 1:
            raise DaggerError(f"--val-episodes must be at least 1, got {self.val_episodes}")
        if self.seed == VALIDATION_SEED or self.seed < 0:
            raise DaggerError(
                f"--seed {self.seed} is the validation episodes' seed or negative: the DAgger "
                "rollouts need start offsets of their own; choose another seed"
            )
        for path in self.configs:
            if not Path(path).is_file():
                raise DaggerError(f"config {path} does not exist")

    def beta_of(self, round_: int) -> float:
        """The expert's share of round ``round_``'s actions (DAgger's decaying mixture)."""
        return self.beta**round_


def run_dagger(
    config: DaggerConfig, out: str | Path, workers: int = 2, log: Callable[[str], None] = print
) -> dict:
    """Run (or resume) every round, then evaluate the last round's best checkpoint on the
    test trajectories; returns the ``result.json`` payload with the rounds."""
    config.validate()
    out = Path(out)
    state = _open_state(out, config)
    configured = _checked_fit_data(config)
    base_root = Path(state.get("base_data") or configured)
    base = open_dataset(base_root, verify=False)
    check_seed_apart(base, config.seed, "DAgger rollout")
    out.mkdir(parents=True, exist_ok=True)  # only once the input is known to be good
    state["base_data"] = str(base_root)
    atomic_write_json(out / ROUNDS, state)  # before round 0: a rerun with other options is refused
    for round_ in range(len(state["rounds"]), config.rounds + 1):
        data = base_root if round_ == 0 else _dataset_version(config, state, base, round_, out)
        previous = state["rounds"][-1]["checkpoint"] if state["rounds"] else None
        row = _train_round(config, round_, data, out, previous if config.warm_start else None)
        row.update(_validation_rollouts(row["checkpoint"], data, config, workers))
        state["rounds"].append(row)
        _log_round(out, row, log)  # first: a kill between logs a round twice, never not at all
        atomic_write_json(out / ROUNDS, state)
        atomic_write_bytes(out / ROUNDS_TABLE, dagger_rounds_table(state["rounds"]).encode())
    return _final_test(state, out, workers, log)


def _open_state(out: Path, config: DaggerConfig) -> dict:
    """``rounds.json`` of an earlier run of the same command, or a fresh state."""
    definition = asdict(config)
    definition["configs"], definition["fit_args"] = list(config.configs), list(config.fit_args)
    path = out / ROUNDS
    if not path.is_file():
        return {"definition": definition, "rounds": []}
    state = json.loads(path.read_text())
    stored, finished = state.get("definition", {}), len(state.get("rounds", [])) - 1
    if finished > config.rounds:
        raise DaggerError(
            f"{out} holds {finished} rounds after round 0; --rounds {config.rounds} would report "
            f"round {finished}'s test as its own; pass --rounds {finished} or more or another --out"
        )
    differing = sorted(k for k in definition if k != "rounds" and stored.get(k) != definition[k])
    if differing:
        raise DaggerError(
            f"{out} holds a DAgger run with other parameters ("
            + ", ".join(f"{k}: {stored.get(k)!r} there, {definition[k]!r} here" for k in differing)
            + "); pass another --out or the same options"
        )
    state["definition"] = definition  # more rounds than before continue the same run
    return state


def _fit_args(config: DaggerConfig, data: Path | None = None, round_: int | None = None,
              out: Path | None = None) -> list[str]:  # fmt: skip
    """The configs and fit arguments, then this round's dataset and run folder (they win)."""
    args = [arg for path in config.configs for arg in ("--config", str(path))]
    args += [*config.fit_args]
    if data is not None:
        args += ["--data.root", str(data)]
    if out is None:
        return args
    return args + run_folder_args(out, "rounds", f"round_{round_}")


def _checked_fit_data(config: DaggerConfig) -> Path:
    """The dataset the configs train on (generated first when it does not exist), once the
    fit they make is known to suit DAgger: a monitored checkpoint to keep each round's best,
    validation rollouts apart from DAgger's own seed."""
    cli = build_fit(_fit_args(config))
    if (rollouts := cli.rollouts()) is not None and rollouts.seed == config.seed:
        raise DaggerError(  # round 1 would draw its validation episodes from round 0's
            f"the config's validation rollouts draw from seed {config.seed}, DAgger's --seed; "
            "choose another --seed"
        )
    checkpoint = cli.trainer.checkpoint_callback
    if checkpoint is None or not getattr(checkpoint, "monitor", None):
        raise DaggerError("a DAgger config needs a ModelCheckpoint with a monitor")
    cli.datamodule.prepare_data()
    return Path(cli.datamodule.root)


def _dataset_version(
    config: DaggerConfig, state: dict, base: Dataset, round_: int, out: Path
) -> Path:
    """Round ``round_``'s dataset: the previous version plus the relabelled rollouts of the
    previous round's best checkpoint (reused when it was written before a kill)."""
    root = out / "data" / f"round_{round_}"
    if (root / "manifest.json").is_file():
        return root
    previous = open_dataset(state["rounds"][-1]["data"], verify=False)
    checkpoint = state["rounds"][-1]["checkpoint"]
    policy = policy_from_checkpoint(read_checkpoint(checkpoint))
    first = (round_ - 1) * config.episodes
    specs = draw_episodes(base, config.episodes, config.seed, first)
    beta = config.beta_of(round_)
    demos, rollouts = collect(
        policy,
        base.task,
        specs,
        beta,
        config.seed,
        first,
        episode_bar("collect", leave=False)(config.episodes),
    )
    info = {
        "round": round_, "seed": config.seed, "episodes": [first, first + config.episodes],
        "beta": beta, "policy": checkpoint,
        "rollout_success_rate": sum(r["success"] for r in rollouts) / len(rollouts),
    }  # fmt: skip
    return aggregate(previous, demos, specs, info, root)


def _train_round(
    config: DaggerConfig, round_: int, data: Path, out: Path, warm_from: str | None
) -> dict:
    """Fit round ``round_`` on ``data`` (resuming its ``last.ckpt`` when one exists, reusing
    its fit when that finished before a kill)."""
    cli = build_fit(_fit_args(config, data, round_, out))
    trainer, model, datamodule = cli.trainer, cli.model, cli.datamodule
    last = Path(trainer.log_dir) / "checkpoints" / "last.ckpt"
    resume = last if last.is_file() else None
    if warm_from is not None and resume is None:
        model.load_state_dict(read_checkpoint(warm_from)["state_dict"])
    fit = cli.fit_once(resume)
    if not fit["best"] or fit["best_score"] is None:
        raise DaggerError("a DAgger config needs a ModelCheckpoint with a monitor")
    # val/loss of the kept checkpoint, without the training-time rollouts
    trainer.callbacks[:] = [c for c in trainer.callbacks if not isinstance(c, RolloutEvaluation)]
    (metrics,) = trainer.validate(
        model, datamodule=datamodule, ckpt_path=fit["best"], verbose=False
    )
    dataset = datamodule.open()
    return {
        "round": round_,
        "data": str(data),
        "checkpoint": fit["best"],
        "monitor": fit["monitor"],
        "best_score": fit["best_score"],
        "val_loss": float(metrics["val/loss"]),
        "epochs": fit["epochs"],
        "expert_labels": len(dataset),
        "training_frames": len(datamodule.split("train")),
        "added_demos": dataset.num_demos - dataset.base_demos,
    }


def _validation_rollouts(checkpoint: str, data: Path, config: DaggerConfig, workers: int) -> dict:
    summary = evaluate_on_validation(checkpoint, data, config.val_episodes, workers)
    return {
        "val_success_rate": summary["success_rate"],
        "val_final_distance": summary["mean_final_distance"],
    }


def _log_round(out: Path, row: dict, log: Callable[[str], None]) -> None:
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(str(out / "rounds")) as writer:
        for tag in ("val_success_rate", "val_loss", "expert_labels", "training_frames"):
            writer.add_scalar(f"dagger/{tag}", row[tag], row["round"])
    log(dagger_round_line(row))


def _final_test(state: dict, out: Path, workers: int, log: Callable[[str], None]) -> dict:
    """The last round's best checkpoint on the test trajectories, once."""
    path = out / RESULT
    if path.is_file():
        summary = json.loads(path.read_text())
        if summary.get("checkpoint") == state["rounds"][-1]["checkpoint"]:
            if "rounds" not in summary:  # killed between the evaluation's write and ours
                summary["rounds"] = state["rounds"]
                atomic_write_json(path, summary)
            log(f"test trajectories: done already ({path})")
            return summary
    last = state["rounds"][-1]
    summary = evaluate_checkpoint(
        last["checkpoint"], data=state["base_data"], workers=workers, out=path,
        progress=episode_bar("test trajectories", leave=False),
    )  # fmt: skip
    summary["rounds"] = state["rounds"]
    atomic_write_json(path, summary)  # again, with the rounds (and its films beside it)
    log(f"test trajectories after round {last['round']}: {test_line(summary, wrote=path)}")
    return summary
