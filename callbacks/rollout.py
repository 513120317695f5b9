"""``RolloutEvaluation``: closed-loop PyBullet evaluation on validation episodes during training.

Every ``every_n_epochs``-th epoch (when it validates), rank 0 runs ``episodes`` *validation*
episodes, drawn from their own ``seed`` (never the demonstrations' or the test trajectories'
seed), with the policy being trained, and logs ``val_rollout/success_rate``,
``val_rollout/final_distance`` and ``val_rollout/min_distance``, a success-versus-threshold
figure and one recorded rollout with the policy's window drawn (a filmstrip and an animated
GIF, in TensorBoard and as a file next to the logs). The numbers are :class:`RolloutMetrics`
(torchmetrics), reduced over the ranks, so ``ModelCheckpoint(monitor="val_rollout/success_rate")``
works under DDP too. The test trajectories are only rolled out after ``fit`` (by the CLI)
and by ``evaluate``.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import torch
from torchmetrics import Metric

from callbacks.folders import run_folder
from lit_attention.data.cache import open_dataset
from lit_attention.data.writing import atomic_write_bytes
from lit_attention.eval.episodes import VALIDATION_SEED, validation_episodes
from lit_attention.eval.metrics import EpisodeResult, summarise_task
from lit_attention.eval.progress import episode_bar
from lit_attention.eval.rollout import EPISODE_TIMEOUT_S, RolloutRunner
from lit_attention.eval.visualise import (
    add_animation,
    filmstrip,
    gif_bytes,
    policy_frames,
    threshold_figure,
)

VALIDATION_EPISODES = 10
"""Episodes per evaluation: about 2 s an epoch with two workers (README, Performance)."""
TAG = "val_rollout"


class RolloutMetrics(Metric):
    """Success rate, mean final and mean minimum distance of rollouts, summed over ranks."""

    full_state_update = False

    def __init__(self) -> None:
        super().__init__()
        for name in ("successes", "final_distance", "min_distance", "episodes", "on_target",
                     "grounded"):  # fmt: skip
            self.add_state(name, default=torch.tensor(0.0, dtype=torch.float64),
                           dist_reduce_fx="sum")  # fmt: skip

    def update(self, results: list[EpisodeResult]) -> None:
        self.successes += sum(r.success for r in results)
        self.final_distance += sum(r.final_distance for r in results)
        self.min_distance += sum(r.min_distance for r in results)
        self.episodes += len(results)
        grounded = [r.grounding for r in results if r.grounding is not None]
        self.on_target += sum(g["on_target_share"] for g in grounded)
        self.grounded += len(grounded)

    def compute(self) -> dict[str, torch.Tensor]:
        count = self.episodes.clamp(min=1)
        figures = {
            "success_rate": self.successes / count,
            "final_distance": self.final_distance / count,
            "min_distance": self.min_distance / count,
        }
        if self.grounded > 0:  # the share of steps the policy looked at the target
            figures["on_target_share"] = self.on_target / self.grounded
        return figures


class RolloutEvaluation(L.Callback):
    """Closed-loop evaluation on validation episodes every few epochs.

    Args:
        every_n_epochs: run after the validation of every n-th epoch (an epoch that does not
            validate rolls nothing out).
        episodes: validation episodes per evaluation.
        seed: seed of the validation episodes; the dataset's demonstration and test seeds are
            refused.
        workers: rollout processes (1 runs in the training process).
        log_media: also log the threshold figure and an animated rollout.
        episode_timeout: seconds an episode may take in a worker before the fit stops.
        data_root: dataset the episodes are drawn for; the CLI sets the DataModule's root.
        grounding: also measure where the policy looked against the target's mask
            (``val_rollout/on_target_share``; :mod:`lit_attention.eval.grounding`).
    """

    def __init__(
        self,
        every_n_epochs: int = 1,
        episodes: int = VALIDATION_EPISODES,
        seed: int = VALIDATION_SEED,
        workers: int = 1,
        log_media: bool = True,
        episode_timeout: float = EPISODE_TIMEOUT_S,
        data_root: str | None = None,
        grounding: bool = True,
    ):
        if every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be at least 1, got {every_n_epochs}")
        if episodes < 1 or workers < 1:
            raise ValueError(f"episodes and workers must be at least 1, got {episodes}, {workers}")
        self.every_n_epochs = every_n_epochs
        self.episodes = episodes
        self.seed = seed
        self.workers = workers
        self.log_media = log_media
        self.episode_timeout = episode_timeout
        self.data_root = data_root
        self.grounding = grounding
        self.metrics = RolloutMetrics()
        self.runner: RolloutRunner | None = None
        self.specs = None
        self.log_dir: str | None = None

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        self.log_dir = run_folder(trainer)
        if self.data_root is None:
            raise ValueError("RolloutEvaluation needs data_root, the dataset to roll out in")
        dataset = open_dataset(self.data_root, verify=False)
        if stage == "fit" and not dataset.test_trajectories:  # refused now, not after training
            raise ValueError(
                f"the dataset {self.data_root} stores no test trajectories, which a fit's best "
                "checkpoint is evaluated on; generate it with --test-trajectories N (N >= 1)"
            )
        self.specs = validation_episodes(dataset, self.episodes, self.seed)
        if trainer.is_global_zero and self.runner is None:
            self.runner = RolloutRunner(
                dataset.task, self.workers, self.episode_timeout, grounding=self.grounding
            )

    def teardown(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if self.runner is not None:
            self.runner.close()
            self.runner = None

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        self.metrics = self.metrics.to(pl_module.device)
        self.metrics.reset()
        results = self._roll_out(trainer, pl_module) if trainer.is_global_zero else []
        self.metrics.update(results)
        for name, value in self.metrics.compute().items():  # a collective call under DDP
            pl_module.log(f"{TAG}/{name}", value.float(), sync_dist=False, rank_zero_only=False)

    def _roll_out(self, trainer: L.Trainer, pl_module: L.LightningModule) -> list[EpisodeResult]:
        shown = trainer.progress_bar_callback is not None  # --trainer.enable_progress_bar
        advance = (
            episode_bar("validation rollouts", leave=False)(len(self.specs)) if shown else None
        )
        results = self.runner.run(pl_module, self.specs, advance)
        task = self.runner.task
        summary = summarise_task(results, task)
        print(  # only rank 0 gets here
            f"validation rollouts epoch {trainer.current_epoch}: success "
            f"{summary['success_rate']:.2f}, final distance "
            f"{summary['mean_final_distance'] * 100:.1f} cm ({len(results)} episodes)",
            flush=True,
        )
        if self.log_media:
            self._log_media(trainer, pl_module, summary)
        return results

    def _log_media(self, trainer: L.Trainer, pl_module: L.LightningModule, summary: dict) -> None:
        step = trainer.current_epoch
        result, observations = self.runner.record(pl_module, self.specs[0])
        frames = policy_frames(pl_module, observations, result.distances)
        experiment = getattr(trainer.logger, "experiment", None)
        if hasattr(experiment, "add_figure"):  # a TensorBoard SummaryWriter
            import matplotlib.pyplot as plt  # after threshold_figure chose the Agg backend

            figure = threshold_figure(summary)
            experiment.add_figure(f"{TAG}/threshold_curve", figure, step)
            plt.close(figure)  # a dummy logger (fast_dev_run) would leave it open
            experiment.add_image(f"{TAG}/episode", filmstrip(frames), step, dataformats="HWC")
            encoded = add_animation(experiment, f"{TAG}/animation", frames, step)
        else:
            encoded = gif_bytes(frames)
        if self.log_dir:
            path = Path(self.log_dir) / "rollouts" / f"epoch_{step:04d}.gif"
            atomic_write_bytes(path, encoded)
