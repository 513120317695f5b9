"""Progress bars over episodes, started once the episodes are known, and over a dataset's
demonstrations as they are generated."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

LOG_INTERVAL_S = 30.0
"""How often a bar redraws when stderr is a file (a log), not a terminal."""

Advance = Callable[[int], None]
"""Called with the number of episodes just finished."""
StartBar = Callable[[int], Advance]
"""Called with the number of episodes once the inputs are checked; returns the bar's advance."""


def episode_bar(desc: str, disable: bool = False, leave: bool = True) -> StartBar:
    """A :data:`StartBar` whose tqdm bar closes itself when its episodes are done."""
    return _bar(desc, "episode", disable, leave)


def cell_bar(desc: str, total: int, disable: bool = False) -> Advance:
    """A tqdm bar over ``total`` cells of a suite (``robustness``), advanced as each ends."""
    return _bar(desc, "cell", disable, True)(total)


def _bar(desc: str, unit: str, disable: bool, leave: bool) -> StartBar:
    def start(total: int) -> Advance:
        from tqdm import tqdm

        interval = 0.1 if sys.stderr.isatty() else LOG_INTERVAL_S  # a log keeps a few lines
        bar = tqdm(total=total, unit=unit, desc=desc, disable=disable, leave=leave,
                   mininterval=interval)  # fmt: skip

        def advance(count: int) -> None:
            bar.update(count)
            if bar.n >= total:
                bar.close()

        return advance

    return start


@contextmanager
def demo_bar(desc: str, total: int, disable: bool = False) -> Iterator[Callable[[int, int], None]]:
    """A tqdm bar over demonstrations, advanced by ``generate_dataset``'s ``progress(done,
    total)``; closed on leaving, however the generation ended."""
    from tqdm import tqdm

    bar = tqdm(total=total, unit="demo", desc=desc, disable=disable)

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    try:
        yield progress
    finally:
        bar.close()
