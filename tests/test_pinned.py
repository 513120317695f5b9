"""Behaviour pinned across refactors: the first two epochs' val/loss of three families on the
tiny dataset (seed 0, fp32), measured before the package was restructured; a deliberate change
of behaviour re-pins its family, saying why."""

from __future__ import annotations

from pathlib import Path

import pytest

from lit_attention.cli import main
from tests.tiny import logged_events, tiny_config

ROOT = Path(__file__).resolve().parents[1]
PINNED = {
    "attention_coord_32x24": [0.17396846413612366, 0.16346676647663116],
    "keypoint_controller": [0.14588412642478943, 0.1340324878692627],
    # re-pinned when padded frames left batch norm's statistics (nn.recurrent.per_frame)
    "soft_context": [0.16535277664661407, 0.16500143706798553],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PINNED))
def test_val_loss_per_epoch_is_unchanged(name, tiny_dataset, tiny_dsae, tmp_path):
    args = tiny_config(
        ROOT / "configs" / f"{name}.yaml", tiny_dataset, tmp_path, every_n_epochs=1000
    )
    if name == "keypoint_controller":
        args += ["--model.dsae_checkpoint", str(tiny_dsae)]
    if name == "soft_context":
        args += ["--model.hidden", "16"]
    fit = ["fit", *args, "--trainer.max_epochs", "2", "--trainer.precision", "32-true"]
    assert main(fit) == 0
    (run,) = (tmp_path / "runs").glob("*/*")
    losses = [event.value for event in logged_events(run).Scalars("val/loss")]
    assert losses == pytest.approx(PINNED[name], rel=1e-4)
