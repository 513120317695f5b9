"""``RolloutEvaluation``: closed-loop PyBullet evaluation during training.

Every ``every_n_epochs`` validation epochs, rank 0 runs the datamodule's test trajectories
with the policy being trained and logs ``rollout/success_rate``, ``rollout/final_distance``
(and ``rollout/min_distance``), a success-versus-threshold figure and one recorded rollout
with the crop box drawn (a filmstrip and an animated GIF, in TensorBoard and as a file next
to the logs). The other ranks receive the numbers by broadcast, so
``ModelCheckpoint(monitor="rollout/success_rate")`` works under DDP too.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L

from lit_attention.data.cache import atomic_write_bytes
from lit_attention.eval.metrics import summarise
from lit_attention.eval.rollout import RolloutRunner, RolloutTask, test_episodes
from lit_attention.eval.visualise import (
    add_animation,
    annotate_frames,
    filmstrip,
    gif_bytes,
    threshold_figure,
)
from lit_attention.sim.env import EPISODE_STEPS


class RolloutEvaluation(L.Callback):
    """Closed-loop evaluation every few epochs.

    Args:
        every_n_epochs: run after every n-th validation epoch.
        trajectories: number of test trajectories (``None``: all the dataset stores).
        steps: actions per episode (thesis: 29 for Scenes 1-5).
        workers: rollout processes (1 runs in the training process).
        test_distractors: ``dataset``, ``scene`` or ``random`` (see ``lit_attention.eval``).
        test_seed: draw fresh episodes from this seed instead of the dataset's test
            trajectories: held-out *validation* episodes, so that a checkpoint chosen on
            ``rollout/success_rate`` is not chosen on the test set.
        log_media: also log the threshold figure and an animated rollout.
    """

    def __init__(
        self,
        every_n_epochs: int = 1,
        trajectories: int | None = None,
        steps: int = EPISODE_STEPS,
        workers: int = 1,
        test_distractors: str = "dataset",
        test_seed: int | None = None,
        log_media: bool = True,
    ):
        if every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be at least 1, got {every_n_epochs}")
        self.every_n_epochs = every_n_epochs
        self.trajectories = trajectories
        self.steps = steps
        self.workers = workers
        self.test_distractors = test_distractors
        self.test_seed = test_seed
        self.log_media = log_media
        self.runner: RolloutRunner | None = None
        self.episodes = None
        self.log_dir: str | None = None

    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        self.log_dir = trainer.log_dir  # a collective call under DDP: every rank asks
        if not trainer.is_global_zero or self.runner is not None:
            return
        dataset = getattr(trainer.datamodule, "dataset", None)
        if dataset is None:
            raise ValueError("RolloutEvaluation needs a datamodule with a dataset cache")
        self.episodes = test_episodes(
            dataset, self.trajectories, self.test_distractors, self.test_seed
        )
        self.runner = RolloutRunner(RolloutTask.from_dataset(dataset, self.steps), self.workers)

    def teardown(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if self.runner is not None:
            self.runner.close()
            self.runner = None

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        metrics = None
        if trainer.is_global_zero:
            metrics = self._evaluate(trainer, pl_module)
        metrics = trainer.strategy.broadcast(metrics, src=0)
        for name, value in metrics.items():
            pl_module.log(name, value, sync_dist=False, rank_zero_only=False)

    def _evaluate(self, trainer: L.Trainer, pl_module: L.LightningModule) -> dict[str, float]:
        results = self.runner.run(pl_module, self.episodes)
        summary = summarise(results)
        print(  # only rank 0 gets here
            f"rollout epoch {trainer.current_epoch}: success {summary['success_rate']:.2f}, "
            f"final distance {summary['mean_final_distance'] * 100:.1f} cm",
            flush=True,
        )
        if self.log_media:
            self._log_media(trainer, pl_module, summary)
        return {
            "rollout/success_rate": summary["success_rate"],
            "rollout/final_distance": summary["mean_final_distance"],
            "rollout/min_distance": summary["mean_min_distance"],
        }

    def _log_media(self, trainer: L.Trainer, pl_module: L.LightningModule, summary: dict) -> None:
        step = trainer.current_epoch
        _, observations = self.runner.record(pl_module, self.episodes[0])
        frames = annotate_frames(observations, getattr(pl_module, "input_spec", None))
        experiment = getattr(trainer.logger, "experiment", None)
        if hasattr(experiment, "add_figure"):  # a TensorBoard SummaryWriter
            experiment.add_figure("rollout/threshold_curve", threshold_figure(summary), step)
            experiment.add_image("rollout/episode", filmstrip(frames), step, dataformats="HWC")
            encoded = add_animation(experiment, "rollout/animation", frames, step)
        else:
            encoded = gif_bytes(frames)
        if self.log_dir:
            path = Path(self.log_dir) / "rollouts" / f"epoch_{step:04d}.gif"
            atomic_write_bytes(path, encoded)
