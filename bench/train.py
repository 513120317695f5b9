"""Benchmark: training samples/s of the Lightning loop against a bare PyTorch loop.

Both loops train the same model on the same in-memory tensors (the DataModule's training
split), with the same batch size and optimiser, for the same number of epochs after one
warm-up epoch; the Lightning figure times its epochs (not the trainer's set-up). The two
alternate for ``--repeats`` rounds and the best of each is kept. Budget: the
Lightning loop at least 0.9x the bare loop.

    python bench/train.py [--data data/scene1] [--epochs 3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import lightning as L
import torch

from datamodules.demonstrations import DemonstrationDataModule, batch_loader
from lit_attention.models.baselines import FullImagePolicy
from lit_attention.models.hard_attention import HardAttentionPolicy

MODELS = {
    "attention_coord_32x24": lambda: HardAttentionPolicy(32, 24, "coord"),
    "full_128x96": lambda: FullImagePolicy(128, 96),
}


def bare_loop(model, datamodule: DemonstrationDataModule, epochs: int) -> float:
    optimiser = model.configure_optimizers()
    model.train()
    loader = batch_loader(datamodule.split("train"), datamodule.batch_size, shuffle=True)
    samples = 0
    start = time.perf_counter()
    for _ in range(epochs):
        for batch in loader:
            optimiser.zero_grad(set_to_none=True)
            loss = model.compute_loss(batch)["loss"]
            loss.backward()
            optimiser.step()
            samples += len(batch["action"])
    return samples / (time.perf_counter() - start)


class EpochTimer(L.Callback):
    """Wall time of each training epoch (the loop itself, without trainer set-up)."""

    def __init__(self):
        self.durations: list[float] = []

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        self._start = time.perf_counter()

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        self.durations.append(time.perf_counter() - self._start)


def lightning_loop(model, datamodule: DemonstrationDataModule, epochs: int) -> float:
    timer = EpochTimer()
    trainer = L.Trainer(
        max_epochs=epochs + 1, accelerator="cpu", devices=1, logger=False, callbacks=[timer],
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
        num_sanity_val_steps=0, limit_val_batches=0,
    )  # fmt: skip
    trainer.fit(model, datamodule=datamodule)
    # The first epoch warms up like the bare loop's warm-up epoch; time the rest.
    return epochs * len(datamodule.split("train")) / sum(timer.durations[1:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3, help="alternating runs; best kept")
    args = parser.parse_args()
    for name, make in MODELS.items():
        datamodule = DemonstrationDataModule(root=args.data)
        datamodule.input_spec = make().input_spec
        datamodule.setup("fit")
        bare_loop(make(), datamodule, 1)  # warm up allocator and kernels
        bare, lit = [], []
        for _ in range(args.repeats):  # alternate so drifts in machine speed hit both alike
            torch.manual_seed(0)
            bare.append(bare_loop(make(), datamodule, args.epochs))
            torch.manual_seed(0)
            lit.append(lightning_loop(make(), datamodule, args.epochs))
        print(f"{name:24s} bare {max(bare):8.0f} samples/s  lightning {max(lit):8.0f} samples/s  "
              f"ratio {max(lit) / max(bare):.2f} (budget 0.90)")  # fmt: skip


if __name__ == "__main__":
    main()
