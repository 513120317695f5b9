"""Benchmark: training samples/s of the Lightning loop against a bare PyTorch loop.

Both loops train the same model on the same in-memory tensors (the DataModule's training
split), with the same batch size and optimiser, for the same number of epochs. Budget: the
Lightning loop at least 0.9x the bare loop.

    python bench/train.py [--data data/scene1] [--epochs 3]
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


def lightning_loop(model, datamodule: DemonstrationDataModule, epochs: int) -> float:
    trainer = L.Trainer(
        max_epochs=epochs, accelerator="cpu", devices=1, logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
        num_sanity_val_steps=0, limit_val_batches=0,
    )  # fmt: skip
    start = time.perf_counter()
    trainer.fit(model, datamodule=datamodule)
    elapsed = time.perf_counter() - start
    return epochs * len(datamodule.split("train")) / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/scene1")
    parser.add_argument("--epochs", type=int, default=3)
    args = parser.parse_args()
    for name, make in MODELS.items():
        torch.manual_seed(0)
        model = make()
        datamodule = DemonstrationDataModule(root=args.data)
        datamodule.input_spec = model.input_spec
        datamodule.setup("fit")
        bare_loop(make(), datamodule, 1)  # warm up allocator and kernels
        bare = bare_loop(make(), datamodule, args.epochs)
        lit = lightning_loop(model, datamodule, args.epochs)
        print(f"{name:24s} bare {bare:8.0f} samples/s  lightning {lit:8.0f} samples/s  "
              f"ratio {lit / bare:.2f} (budget 0.90)")  # fmt: skip


if __name__ == "__main__":
    main()
