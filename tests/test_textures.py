"""Plain textures: the same scenes and episodes with the target's and table's fine detail left
out (``generate --textures plain``)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from datamodules.demonstrations import DemonstrationDataModule
from lit_attention import keys
from lit_attention.data.cache import ARRAY_FILES, DatasetError, open_dataset
from lit_attention.data.generate import generate_dataset
from lit_attention.eval.episodes import check_render_settings
from lit_attention.report.tables import protocol_name

from .conftest import TINY
from .tiny import generate_error

TWO = replace(TINY, demos=2, test_trajectories=1)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    folder = tmp_path_factory.mktemp("textures")
    detailed = generate_dataset(TWO, folder / "detailed")
    plain = generate_dataset(replace(TWO, textures="plain"), folder / "plain")
    return open_dataset(detailed), open_dataset(plain)


def test_plain_textures_change_the_images_alone(pair):
    detailed, plain = pair
    for key in ARRAY_FILES:
        same = np.array_equal(detailed.arrays[key], plain.arrays[key])
        assert same == (key != keys.IMAGE), key  # the episodes and labels are the same
    assert plain.task.textures == "plain" and detailed.task.textures == "detailed"
    assert plain.manifest["generator"]["textures"] == "plain"
    assert plain.render_settings["renderer"]["textures"] == "plain"


def test_a_policy_is_not_scored_on_textures_it_was_not_trained_on(pair, tmp_path):
    detailed, plain = pair
    with pytest.raises(ValueError, match="renderer.textures 'detailed' in training, 'plain'"):
        check_render_settings(detailed.render_settings, plain)
    with pytest.raises(DatasetError, match="textures='plain' but the config says data.textures"):
        DemonstrationDataModule(str(plain.root), textures="detailed").open()
    manifest = json.loads((detailed.root / "manifest.json").read_text())
    del manifest["renderer"]["textures"], manifest["generator"]["textures"]  # an older dataset
    older = replace(detailed, manifest=manifest)
    check_render_settings(detailed.render_settings, older)  # reads as detailed
    recorded_before = {**detailed.render_settings, "renderer": manifest["renderer"]}
    check_render_settings(recorded_before, detailed)  # a checkpoint from before textures
    with pytest.raises(ValueError, match="renderer.textures 'detailed' in training, 'plain'"):
        check_render_settings(recorded_before, plain)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--textures", "shiny"], "textures 'shiny' are not offered by the reaching task"),
        (["--task", "disc-insertion", "--textures", "plain"], "choose one of detailed"),
    ],
)
def test_bad_textures_are_one_error_line(tmp_path, args, fragment):
    assert fragment in generate_error(args, tmp_path / "x")


def test_reports_keep_plain_runs_in_tables_of_their_own():
    assert protocol_name(("bc", 0.0, "random", 1, "plain")) == (
        "behavioural cloning on the thesis's demonstrations, target placement random, plain "
        "textures"
    )
