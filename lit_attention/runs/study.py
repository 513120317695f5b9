"""The Optuna side of the sweeps: what a sweep varies (:class:`Space`), its study in a journal
file or an RDB shared by workers on several machines, and the bookkeeping that lets concurrent
and killed workers share it (grid points queued once, trials of dead workers failed)."""

from __future__ import annotations

import json
import os
import random
import socket
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import optuna
from optuna.trial import TrialState

from lit_attention.data.writing import atomic_write_json

SWEEPS = ("window-size", "feature-index")


WINDOW_WIDTHS = (24, 128)  # the window-size search space (original code section 4)


WINDOW_HEIGHTS = (24, 96)


RANDOM_TRIALS = 5  # random trials before the Gaussian process (original code: 5 Sobol trials)


WINDOW_TRIALS = 64  # original code: 64 trials


STUDY_MARKER = "study.json"
"""Names the study whose sweep a folder holds."""
COUNTED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)  # toward --trials


JOURNAL = "study.journal"


class SweepError(ValueError):
    """A sweep that cannot run as asked; the message says why in one line."""


def window_size(width_offset: float, height_offset: float) -> tuple[int, int]:
    """Offsets in [0, 1] as a window in pixels of the 128x96 image."""
    (w0, w1), (h0, h1) = WINDOW_WIDTHS, WINDOW_HEIGHTS
    return round(w0 + width_offset * (w1 - w0)), round(h0 + height_offset * (h1 - h0))


@dataclass(frozen=True)
class Space:
    """What a sweep varies: the trial's fit arguments, its sampler and its default length."""

    kind: str
    keypoints: int = 64

    def __post_init__(self) -> None:
        if self.keypoints < 1:
            raise SweepError(f"--keypoints must be at least 1, got {self.keypoints}")

    def fit_args(self, trial: optuna.Trial) -> list[str]:
        if self.kind == "window-size":
            width, height = window_size(
                trial.suggest_float("width_offset", 0.0, 1.0),
                trial.suggest_float("height_offset", 0.0, 1.0),
            )
            trial.set_user_attr("window", [width, height])
            return ["--model.window_width", str(width), "--model.window_height", str(height)]
        index = trial.suggest_int("feature_index", 0, self.keypoints - 1)
        return ["--model.feature_index", str(index)]

    def sampler(self, seed: int) -> optuna.samplers.BaseSampler:
        if self.kind == "window-size":
            return optuna.samplers.GPSampler(seed=seed, n_startup_trials=RANDOM_TRIALS)
        # a grid sweep's trials are all queued (``grid``); Optuna's GridSampler is not used,
        # as with ask-and-tell it raises once the grid is done
        return optuna.samplers.RandomSampler(seed)

    def default_trials(self) -> int:
        return WINDOW_TRIALS if self.kind == "window-size" else self.keypoints

    def grid(self, seed: int) -> list[dict] | None:
        """Every point of a grid sweep in the order the trials take them (``None``: not a
        grid)."""
        if self.kind == "window-size":
            return None
        points = [{"feature_index": index} for index in range(self.keypoints)]
        return random.Random(seed).sample(points, len(points))


def enqueue_missing(study: optuna.Study, grid: list[dict], trials: int) -> int:
    """Queue the grid points no trial holds yet, up to ``trials`` trials in all; returns how
    many. Concurrent workers then take distinct points: Optuna's GridSampler alone lets two
    workers draw the same point, and a fixed trial count would then skip others."""
    held = study.get_trials(deepcopy=False, states=(*COUNTED, TrialState.WAITING))
    taken = [trial.system_attrs.get("fixed_params") or trial.params for trial in held]
    missing = [point for point in grid if point not in taken][: max(0, trials - len(held))]
    for point in missing:
        study.enqueue_trial(point)
    return len(missing)


def check_folder(out: Path, name: str) -> None:
    """Refuse a folder another study's sweep holds (trial numbers start at 0 in every study,
    so two would share ``trials/trial_N`` and the summary)."""
    marker = out / STUDY_MARKER
    if marker.is_file() and (held := json.loads(marker.read_text())["study"]) != name:
        raise SweepError(f"{out} holds the sweep {held!r}, not {name!r}; pass another --out")


def open_study(
    space: Space, out: Path, storage: str | None, name: str, definition: dict, seed: int
) -> optuna.Study:
    """The sweep's study, created or joined; refuses a study of that name defined otherwise,
    and a folder that holds another study's sweep; then marks ``out`` as this study's."""
    check_folder(out, name)
    with warnings.catch_warnings():  # the journal, GP sampler and heartbeat: "experimental"
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        try:
            if storage is None:
                out.mkdir(parents=True, exist_ok=True)
                backend = optuna.storages.journal.JournalFileBackend(str(out / JOURNAL))
                store: optuna.storages.BaseStorage = optuna.storages.JournalStorage(backend)
            else:
                store = optuna.storages.RDBStorage(
                    storage, heartbeat_interval=60, grace_period=180,
                    heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(),
                )  # fmt: skip
            study = optuna.create_study(
                study_name=name, storage=store, direction="minimize", load_if_exists=True,
                sampler=space.sampler(seed), pruner=optuna.pruners.MedianPruner(RANDOM_TRIALS, 3),
            )  # fmt: skip
        except (ImportError, ValueError, RuntimeError, OSError) as error:
            raise SweepError(f"cannot open the study storage {storage or out / JOURNAL}: "
                             f"{str(error).splitlines()[0]}") from None  # fmt: skip
        except Exception as error:  # SQLAlchemy's OperationalError: an unreachable server
            raise SweepError(f"cannot reach the study storage {storage}: "
                             f"{str(error).splitlines()[0]}") from None  # fmt: skip
    stored = study.user_attrs.get("definition")
    if stored is None or (stored != definition and not study.get_trials(states=COUNTED)):
        study.set_user_attr("definition", definition)  # new, or nothing trained to keep apart
    elif stored != definition:
        differing = sorted(k for k in definition if stored.get(k) != definition[k])
        raise SweepError(
            f"a study named {name!r} already exists with other parameters ("
            + ", ".join(f"{k}: {stored.get(k)!r} there, {definition[k]!r} here" for k in differing)
            + "); pass another --out directory (with --storage, another --study name too)"
        )
    if not (out / STUDY_MARKER).is_file():
        atomic_write_json(out / STUDY_MARKER, {"study": name})
    return study


class LastTrialTaken(Exception):
    """Another worker took the study's last trial while this one asked for its own."""


def trained_before(study: optuna.Study, trial: optuna.Trial) -> optuna.trial.FrozenTrial | None:
    """A finished trial that trained the same arguments: the sampler proposed offsets that
    round to a window already trained (the GP sampler returns to its optimum often)."""
    args = trial.user_attrs["fit_args"]
    for other in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)):
        if other.user_attrs.get("fit_args") == args and "repeat_of" not in other.user_attrs:
            return other
    return None


def counted_trials(study: optuna.Study) -> int:
    """How many trials count toward ``--trials`` (finished, pruned or running), once the
    running trials whose worker stopped beating (an RDB storage's heartbeat, on any machine)
    are failed and queued again."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
    return len(study.get_trials(deepcopy=False, states=COUNTED))


@contextmanager
def quiet_optuna() -> Iterator[None]:
    """Optuna's own trial lines off: the sweep prints its own, and a diverged trial's error
    without Optuna's traceback."""
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    try:
        yield
    finally:
        optuna.logging.set_verbosity(verbosity)


def mark_worker(trial: optuna.Trial) -> None:
    """Record the process that runs the trial: its host, pid and start time (a pid alone may
    be another process's after a reboot), for :func:`fail_dead_trials`."""
    trial.set_user_attr("pid", os.getpid())
    trial.set_user_attr("host", socket.gethostname())
    trial.set_user_attr("started", _start_time(os.getpid()))


def _start_time(pid: int) -> str | None:
    """A process's start time in clock ticks since boot (``/proc/PID/stat``, field 22)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1].split()[19]
    except (OSError, IndexError):
        return None


def fail_dead_trials(study: optuna.Study) -> int:
    """Mark RUNNING trials whose worker process on this machine is gone as FAIL (a killed
    sweep), so that a resumed sweep runs them again; returns how many."""
    host, failed = socket.gethostname(), 0
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        pid = trial.user_attrs.get("pid")
        started = trial.user_attrs.get("started")
        if trial.user_attrs.get("host") == host and pid is not None and not _alive(pid, started):
            study._storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
            failed += 1
    return failed


def _alive(pid: int, started: str | None = None) -> bool:
    if pid == os.getpid():
        return True
    if started is not None and _start_time(pid) not in (None, started):
        return False  # the pid is another, later process's
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    stat = Path(f"/proc/{pid}/stat")  # a zombie (killed, not yet reaped) is not alive
    return not (stat.is_file() and stat.read_text().split(") ")[-1].startswith("Z"))
