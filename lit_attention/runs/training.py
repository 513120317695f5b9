"""The one way the project runs a fit: the LightningCLI subclass and its base config.

``fit``, ``validate`` and ``test`` (and ``lightning fit``), ``reproduce``, ``sweep`` and
``dagger`` all build their runs with :func:`cli_main`, in the calling process. In-process,
because the sweeps and DAgger need the fitted trainer itself (a trial reports every epoch's
``val/loss`` to Optuna; a DAgger round reads its best checkpoint and warm-starts the next
model from it), which a subprocess would have to send back by files; a grid's runs go the same
way so that every fit is configured, checked and evaluated by the same code.
"""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

import lightning as L
from lightning.pytorch.cli import LightningCLI, SaveConfigCallback

from callbacks.clock import FitClock
from callbacks.folders import run_folder
from callbacks.guard import NonFiniteError, NonFiniteGuard
from callbacks.quiet import ParameterCount, QuietProgressBar, quiet_known_warnings
from callbacks.rollout import TAG as ROLLOUT_TAG
from callbacks.rollout import RolloutEvaluation
from lit_attention.common.errors import LIGHTNING_COMMANDS, UsageError
from lit_attention.data.writing import atomic_write_json
from lit_attention.policy import TRUSTED_PACKAGES, import_class, is_trusted
from lit_attention.report.summaries import figures_line, test_line
from lit_attention.runs.configs import BASE_CONFIG, with_shipped_configs

"""Data, trainer and callbacks shared by every model config: LightningCLI reads it first."""
FIT_FINISHED = "fit_finished.json"
"""In a run's folder once its fit has finished: what :meth:`LitAttentionCLI.fit_once` kept."""


def class_paths(node) -> Iterator[str]:
    """Every ``class_path`` in a parsed config (any nesting)."""
    if hasattr(node, "items"):
        for key, value in node.items():
            if key == "class_path" and isinstance(value, str):
                yield value
            else:
                yield from class_paths(value)
    elif isinstance(node, list | tuple):
        for item in node:
            yield from class_paths(item)


def align_rollout_checkpoints(callbacks: Sequence) -> None:
    """A configured checkpoint that monitors ``val_rollout/...`` saves on the epochs that
    roll out: its ``every_n_epochs`` becomes the rollouts' (in the parsed config, so the
    run's saved config says so). Lightning refuses a monitored key missing after validation.
    """

    def init_args(kind: str) -> list:
        return [c.init_args for c in callbacks if c.get("class_path", "").endswith(kind)]

    rollouts = init_args(".RolloutEvaluation")
    for args in init_args(".ModelCheckpoint") if rollouts else []:
        if (args.get("monitor") or "").startswith(f"{ROLLOUT_TAG}/"):
            args.every_n_epochs = rollouts[0].get("every_n_epochs", 1)


class RunConfig(SaveConfigCallback):
    """Saves the parsed config as ``config.yaml`` in the run's folder, and nowhere when the
    run has none (``--trainer.logger false``, ``fast_dev_run``), never in the working
    directory."""

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if run_folder(trainer) is not None:
            super().setup(trainer, pl_module, stage)


class LitAttentionCLI(LightningCLI):
    """Checks and wires the parsed config, saves it with each run and, after ``fit``,
    evaluates the best checkpoint closed-loop on all the dataset's test trajectories
    when a ``RolloutEvaluation`` callback is configured (writing ``result.json``)."""

    def _instantiate_trainer(self, config: dict, callbacks: list) -> L.Trainer:
        if config.get("enable_progress_bar") is False:  # Lightning refuses a bar told to hide
            defaults = self.trainer_defaults["callbacks"]
            bars = [c for c in defaults if not isinstance(c, QuietProgressBar)]
            self.trainer_defaults = {**self.trainer_defaults, "callbacks": bars}
        return super()._instantiate_trainer(config, callbacks)

    def before_instantiate_classes(self) -> None:
        config = self.config[self.subcommand] if self.subcommand else self.config
        for path in class_paths(config):
            if not is_trusted(path):
                raise UsageError(
                    f"class_path {path!r} is not part of {', '.join(TRUSTED_PACKAGES)}; "
                    "refused, since a config may only name the project's classes"
                )
        self._set_precision(config)
        data_root = config.data.init_args.get("root") if config.get("data") else None
        callbacks = config.trainer.get("callbacks") or []
        for callback in callbacks:
            args = callback.get("init_args")
            if args is not None and "data_root" in args and args.data_root is None:
                args.data_root = data_root  # roll out (or draw) where the data lives
        align_rollout_checkpoints(callbacks)
        if self.subcommand == "fit" and config.get("ckpt_path"):
            self._resume_in_run_folder(config)

    def _set_precision(self, config) -> None:
        # The precision policy (lit_attention.common.precision): bf16 mixed precision on a CPU
        # with native bf16 unless --trainer.precision says otherwise; stated once.
        from lightning.pytorch.utilities import rank_zero_info

        from lit_attention.common.precision import default_precision

        trainer = config.trainer
        if trainer.precision is None:
            model = import_class(config.model.class_path)
            trainer.precision, reason = default_precision(trainer.accelerator, model)
        else:
            reason = "as set by --trainer.precision or the config"
        rank_zero_info(f"precision {trainer.precision}: {reason}")

    def _resume_in_run_folder(self, config) -> None:
        """``--ckpt_path RUN/checkpoints/last.ckpt`` continues in RUN, not a new version."""
        logger = config.trainer.get("logger")
        ckpt = Path(config.ckpt_path).resolve()
        if not hasattr(logger, "init_args") or ckpt.parent.name != "checkpoints":
            return
        args = logger.init_args
        run = ckpt.parent.parent
        if args.get("version") is not None or "save_dir" not in args:
            return
        if (Path(args.save_dir) / (args.get("name") or "")).resolve() == run.parent:
            args.version = run.name

    def instantiate_classes(self) -> None:
        super().instantiate_classes()
        # The model chooses what the DataModule prepares (its input, its windows, features).
        if hasattr(self.model, "data_request") and hasattr(self.datamodule, "use"):
            self.datamodule.use(self.model.data_request())

    def _parse_ckpt_path(self) -> None:
        # LightningCLI silently swaps the configured model for the checkpoint's; a
        # checkpoint of another family is a mistake worth an error instead. Reading it
        # here also refuses a corrupt or unsafe file before Lightning opens it.
        from lit_attention.common.checkpoints import read_checkpoint
        from lit_attention.models.base import family_mismatch, stored_policy_class

        subcommand = self.config.get("subcommand")
        ckpt = self.config[subcommand].get("ckpt_path") if subcommand else None
        if ckpt:
            stored = stored_policy_class(read_checkpoint(ckpt, option="--ckpt_path"))
            wanted = self.config[subcommand].model.class_path
            if stored and stored != wanted:
                raise ValueError(family_mismatch(stored, wanted))
        super()._parse_ckpt_path()

    def _run_subcommand(self, subcommand: str) -> None:
        if subcommand in ("validate", "test") and not self.config_init[subcommand].get("ckpt_path"):
            print(
                f"warning: {subcommand} without --ckpt_path scores the model's untrained "
                "weights; pass --ckpt_path RUN/checkpoints/best-EPOCH.ckpt",
                file=sys.stderr,
            )
        folder = run_folder(self.trainer) if subcommand == "fit" else None
        fresh = folder is not None and not Path(folder).exists()
        try:
            super()._run_subcommand(subcommand)
        except NonFiniteError as error:
            if subcommand == "fit":  # keep the last good checkpoint's result
                self.after_fit()
            raise UsageError(str(error)) from None
        except Exception:
            if fresh and self.trainer.is_global_zero and self.trainer.global_step == 0:
                _remove_if_untrained(Path(folder))
            raise

    def after_fit(self) -> None:
        folder = run_folder(self.trainer)  # before any rank returns: a collective call
        best = self.best_checkpoint()
        if not self.trainer.is_global_zero or not best:
            return
        out = Path(folder) / "result.json" if folder else None
        if self.rollouts() is None:  # a DSAE, say: its best checkpoint and what it recorded
            from lit_attention.runs.evaluation import checkpoint_result

            print(figures_line(checkpoint_result(best, out), out))
            return
        print("final " + test_line(self.test_best(out), best, out))

    def rollouts(self) -> RolloutEvaluation | None:
        return next((c for c in self.trainer.callbacks if isinstance(c, RolloutEvaluation)), None)

    def best_checkpoint(self) -> str:
        """The fitted trainer's best checkpoint ("" when none was kept)."""
        return getattr(self.trainer.checkpoint_callback, "best_model_path", "")

    def fit_once(self, resume: Path | None) -> dict:
        """Fit, from ``resume`` (a ``last.ckpt``) where given, unless the run's folder records
        that its fit finished; what the fit kept: the best checkpoint (``best``), its
        ``monitor`` and ``best_score``, the ``epochs``. Resuming the ``last.ckpt`` of a
        finished fit would train on (Lightning keeps no ``should_stop`` in a checkpoint: the
        epoch early stopping ended on, resumed, trains one more, and more if it improves), so
        a run killed after its fit, while it was tested, reuses the fit instead."""
        folder = run_folder(self.trainer)
        marker = Path(folder) / FIT_FINISHED if folder else None
        if marker is not None and marker.is_file():
            return json.loads(marker.read_text())
        self.trainer.fit(self.model, datamodule=self.datamodule, ckpt_path=resume)
        callback = self.trainer.checkpoint_callback
        score = getattr(callback, "best_model_score", None)
        finished = {
            "best": self.best_checkpoint(),
            "monitor": getattr(callback, "monitor", None),
            "best_score": None if score is None else float(score),
            "epochs": self.trainer.current_epoch,
        }
        if marker is not None and finished["best"] and not self.trainer.interrupted:
            atomic_write_json(marker, finished)
        return finished

    def test_best(self, out: Path | None, checkpoint: str | None = None) -> dict:
        """The best checkpoint (or ``checkpoint``) on all the dataset's test trajectories,
        closed loop, with the rollout callback's dataset and workers; ``result.json`` goes to
        ``out`` (not None)."""
        from lit_attention.eval.progress import episode_bar
        from lit_attention.runs.evaluation import evaluate_checkpoint

        rollout = self.rollouts()
        assert rollout is not None, "test_best needs a RolloutEvaluation callback"
        best = checkpoint or self.best_checkpoint()
        shown = self.trainer.progress_bar_callback is not None  # --trainer.enable_progress_bar
        bar = episode_bar("test trajectories", disable=not shown, leave=False)
        return evaluate_checkpoint(
            best, data=rollout.data_root, workers=rollout.workers, out=out, progress=bar
        )


def _remove_if_untrained(folder: Path) -> None:
    """Remove the folder a failed fit made before its first step and checkpoint (a bad
    dataset, say), so that failed tries neither leave empty runs nor use up version numbers."""
    if folder.is_dir() and not any(folder.rglob("*.ckpt")):
        shutil.rmtree(folder)


class _ParsedOnly(LitAttentionCLI):
    """Parses and checks a fit's config and builds its model, DataModule and callbacks (their
    constructors check their values and find their frozen parts), not the trainer."""

    def _set_seed(self) -> None:
        pass  # each run seeds itself

    def _set_precision(self, config) -> None:
        pass  # chosen, and stated, when the fit is built

    def instantiate_classes(self) -> None:
        self.datamodule = self.parser.instantiate_classes(self.config)["data"]


def cli_main(args: list[str] | None = None, run: bool = True, cli_class: type = LitAttentionCLI):
    """Run the LightningCLI (``args`` includes the subcommand; ``None`` reads ``sys.argv``).

    Any LightningModule and DataModule of the package can be named by ``class_path``; the
    shared ``configs/base.yaml`` is read before the ``--config`` files."""
    quiet_known_warnings()
    if args is None:  # DDP relaunches sys.argv as it is
        sys.argv[1:] = with_shipped_configs(sys.argv[1:])
    args = None if args is None else with_shipped_configs(args)
    defaults = [str(BASE_CONFIG)] if BASE_CONFIG.is_file() else []
    # An abbreviated option (--trainer.max_epoch) is refused, not taken for the one it
    # starts: a misspelt key must not silently set another.
    common = {"exit_on_error": False, "allow_abbrev": False}
    parser = {"default_config_files": defaults, **common}
    if run:  # the base config belongs to each subcommand's parser
        parser = {**common, **{c: parser for c in LIGHTNING_COMMANDS}}
    return cli_class(
        L.LightningModule,
        L.LightningDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        seed_everything_default=0,
        save_config_callback=RunConfig,
        save_config_kwargs={"overwrite": True},
        trainer_defaults={
            "callbacks": [NonFiniteGuard(), FitClock(), QuietProgressBar(), ParameterCount()],
            "enable_model_summary": False,  # ParameterCount's line instead of the table
        },
        parser_kwargs=parser,
        args=args,
        run=run,
    )


def run_folder_args(save_dir: str | Path, name: str, version: str) -> list[str]:
    """Fit arguments that put a run's logs and checkpoints in ``SAVE_DIR/NAME/VERSION``."""
    options = {"save_dir": str(save_dir), "name": name, "version": version}
    return [arg for key, value in options.items()
            for arg in (f"--trainer.logger.init_args.{key}", value)]  # fmt: skip


def build_fit(args: Sequence[str]) -> LitAttentionCLI:
    """The configured model, DataModule and trainer of a fit (``args`` without the
    subcommand), not yet run: the caller fits, as a sweep trial or a DAgger round does."""
    return cli_main(list(args), run=False)


def check_fit(args: Sequence[str]) -> L.LightningDataModule:
    """Parse a fit's arguments as :func:`build_fit` does and build its parts (not its trainer
    or data), returning its DataModule: a grid finds a misspelt key, a wrong type, a bad value
    or a missing frozen part in any of its configs before its first run trains."""
    return cli_main(list(args), run=False, cli_class=_ParsedOnly).datamodule


def measuring_trainer(
    model: L.LightningModule, callbacks: Sequence[L.Callback], max_epochs: int, **limits
) -> L.Trainer:
    """A CPU trainer in the precision a fit of ``model`` would choose, without the fit's
    logging, checkpoints, progress bar and sanity check: what a benchmark's Lightning arm
    times. ``limits`` are further ``Trainer`` arguments (``limit_train_batches``, ...)."""
    from lit_attention.common.precision import default_precision

    quiet_known_warnings()
    precision, _ = default_precision("cpu", type(model))
    return L.Trainer(
        max_epochs=max_epochs, accelerator="cpu", devices=1, precision=precision, logger=False,
        callbacks=list(callbacks), enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, num_sanity_val_steps=0, **limits,
    )  # fmt: skip
