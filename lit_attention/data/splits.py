"""The split of a dataset by whole demonstrations, in order (original code section 4): the
first 80% train, the next 10% validate, the last 10% test; a smaller training fraction comes
from the start of the training block while validation and test stay fixed."""

from __future__ import annotations

TRAIN_BLOCK = 0.8  # 80/10/10 split by whole demonstrations, in order (original code)


VAL_BLOCK = 0.1
RL_TRAIN_BLOCK = 0.6  # the RL cropping agent: 60% train, 30% validate, 10% unused (thesis 8.2)


def _block_ends(num_demos: int) -> tuple[int, int]:
    train_end = int(round(TRAIN_BLOCK * num_demos))
    return train_end, train_end + max(1, int(round(VAL_BLOCK * num_demos)))


def minimum_demos() -> int:
    """The fewest demonstrations that give every split at least one."""
    n = 1
    while not (_block_ends(n)[0] >= 1 and _block_ends(n)[1] < n):
        n += 1
    return n


def split_demos(num_demos: int, train_fraction: float) -> tuple[range, range, range]:
    """Demo indices of the train, validation and test splits (each at least one demo)."""
    if not 0.05 <= train_fraction <= TRAIN_BLOCK:
        raise ValueError(f"train_fraction {train_fraction} must be in 0.05..{TRAIN_BLOCK}")
    train_end, val_end = _block_ends(num_demos)
    if train_end < 1 or val_end >= num_demos:
        raise ValueError(
            f"a dataset of {num_demos} demonstrations is too small to split 80/10/10 "
            f"(at least {minimum_demos()} are needed)"
        )
    train_count = min(train_end, max(1, int(round(train_fraction * num_demos))))
    return range(0, train_count), range(train_end, val_end), range(val_end, num_demos)


def rl_splits(num_demos: int) -> tuple[range, range]:
    """The RL cropping agent's training and validation demonstrations (thesis section 8.2):
    the first 60%, then the 30% up to the test block, which stays unused."""
    _, val_end = _block_ends(num_demos)
    train_end = max(1, int(round(RL_TRAIN_BLOCK * num_demos)))
    if val_end >= num_demos or train_end >= val_end:
        raise ValueError(f"a dataset of {num_demos} demonstrations is too small to split 60/30/10")
    return range(0, train_end), range(train_end, val_end)
