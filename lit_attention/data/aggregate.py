"""Dataset versions that add demonstrations to the training block only (DAgger's aggregation).

A version is a complete dataset cache: the base dataset's arrays and demonstrations followed
by the new ones, the same test trajectories, and a manifest whose ``aggregation`` section
names how many demonstrations the base had (``base_demos``: the 80/10/10 split is always cut
from these, so the validation and test blocks stay exactly the base's) and every round that
added demonstrations (its seed, its policy, its demonstrations and frames). It is written in
``NAME.partial/`` and renamed into place when complete, like a generated dataset.
"""

from __future__ import annotations

import copy
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lit_attention import keys
from lit_attention.data.cache import (
    AGGREGATION,
    ARRAY_FILES,
    DEMOS,
    MANIFEST,
    TEST_TRAJECTORIES,
    Dataset,
    check_episode_files,
    partial_path,
    publish,
    spec_checksums,
    write_arrays,
)
from lit_attention.data.writing import atomic_write_json
from lit_attention.sim.scenes import EpisodeSpec


def added_rounds(manifest: dict) -> list[dict]:
    """The rounds that added demonstrations to a dataset, oldest first."""
    return list(manifest.get(AGGREGATION, {}).get("rounds", []))


def aggregate(
    base: Dataset,
    demos: Sequence[dict[str, np.ndarray]],
    specs: Sequence[EpisodeSpec],
    round_info: dict,
    out: str | Path,
) -> Path:
    """Write ``base`` plus ``demos`` (cache arrays without ``demo_index``, one dict each, with
    their episode ``specs``) as a new dataset at ``out``; ``round_info`` describes the round
    in the manifest. Returns ``out``."""
    if len(demos) != len(specs) or not demos:
        raise ValueError(f"aggregate needs one spec per new demonstration, got {len(demos)} "
                         f"demonstrations and {len(specs)} specs")  # fmt: skip
    check_episode_files(base)  # the test trajectories are copied on: they must be the base's
    root = Path(out)
    partial = partial_path(root)
    if partial.exists():
        shutil.rmtree(partial)  # an interrupted write: collection is deterministic, start over
    partial.mkdir(parents=True)
    first = base.num_demos
    parts = {key: [np.asarray(base.arrays[key])] for key in ARRAY_FILES}
    for offset, demo in enumerate(demos):
        count = len(demo[keys.ACTION])
        parts[keys.DEMO_INDEX].append(np.full(count, first + offset, dtype=np.int32))
        for key in ARRAY_FILES:
            if key != keys.DEMO_INDEX:
                parts[key].append(demo[key].astype(base.arrays[key].dtype, copy=False))
    arrays = {key: np.concatenate(chunks) for key, chunks in parts.items()}
    entries = write_arrays(partial, arrays)
    atomic_write_json(
        partial / DEMOS, [d.to_dict() for d in base.demos] + [s.to_dict() for s in specs]
    )
    shutil.copyfile(base.root / TEST_TRAJECTORIES, partial / TEST_TRAJECTORIES)

    manifest = copy.deepcopy(base.manifest)
    added = len(arrays[keys.ACTION]) - len(base)
    info = {**round_info, "demos": [first, first + len(demos)], "frames": int(added)}
    manifest[AGGREGATION] = {
        "base_demos": base.base_demos,
        "rounds": [*added_rounds(base.manifest), info],
    }
    manifest["counts"].update(
        demos=first + len(demos),
        samples=int(len(arrays[keys.ACTION])),
        backtrack_samples=int(arrays[keys.IS_BACKTRACK].sum()),
    )
    manifest["arrays"] = entries
    manifest["specs"] = spec_checksums(partial)
    atomic_write_json(partial / MANIFEST, manifest)  # written last: marks the data complete
    publish(partial, root)
    return root
