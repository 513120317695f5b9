"""The records behind a report, kept beside its tables.

``report`` writes every evaluation it rendered to ``OUT/records.jsonl``, one record a line,
and reads such files back among its inputs. A published table can then be rendered again,
with new results added, after the run folders it came from are gone (a ``result.json`` holds
every episode's trajectory, about 100 KB; a record holds what the tables read, about 4 KB).

A record read from a ``result.json`` comes before the stored ones, so that where a stored
record and a fresh one are of the same cell and seed the fresh one fills the cell (a table
keeps the first record of a seed). A stored record of the same evaluation as a fresh one
(equal in all but its path), or of the same file read again (its path, seed, scene and test
episodes: a rerun in the same folder, or a result read anew by a newer ``report``), gives way
to the fresh one.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from lit_attention.data.writing import atomic_write_bytes
from lit_attention.report.records import Record, load_records

RECORDS_FILE = "records.jsonl"
STORE_SUFFIX = ".jsonl"  # an input with this suffix is a store, not a result file
_TUPLES = ("outcomes", "final_distances")  # tuples in a Record, lists in JSON


def is_store(path: Path) -> bool:
    return path.suffix == STORE_SUFFIX


def record_line(record: Record) -> str:
    """One record as one JSON line (its path as a string)."""
    fields = dataclasses.asdict(record)
    fields["path"] = str(record.path)
    return json.dumps(fields, sort_keys=True)


def record_from_line(line: str, source: Path, number: int) -> Record:
    """The record of one stored line; a line that is not one is refused, naming it."""
    try:
        fields = json.loads(line)
        fields["path"] = Path(fields["path"])
        for name in _TUPLES:
            if not isinstance(fields[name], list):
                raise TypeError(f"{name} is not a list")
            fields[name] = tuple(fields[name])
        if not all(isinstance(o, bool) for o in fields["outcomes"]):
            raise TypeError("outcomes are not all true or false")
        if not all(_is_number(d) for d in fields["final_distances"]):
            raise TypeError("final_distances are not all numbers")
        if fields["seed"] is not None and not _is_integer(fields["seed"]):
            raise TypeError(f"seed {fields['seed']!r} is not an integer")
        return Record(**fields)
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{source}:{number} is not a record written by report ({error})") from None


def _is_integer(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return _is_integer(value) or isinstance(value, float)


def read_store(path: Path) -> list[Record]:
    """Every record of a store file, in its order."""
    if not path.is_file():
        raise ValueError(f"no records file at {path}: name a {RECORDS_FILE} written by report")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a {RECORDS_FILE} written by report (not text)") from None
    return [record_from_line(line, path, n) for n, line in enumerate(lines, 1) if line.strip()]


def write_store(path: Path, records: list[Record]) -> None:
    """The records, a line each, written atomically."""
    atomic_write_bytes(path, "".join(record_line(r) + "\n" for r in records).encode())


def _content(record: Record) -> str:
    """What identifies an evaluation: everything but its path, as text (NaN equals NaN)."""
    return record_line(dataclasses.replace(record, path=Path()))


def _source(record: Record) -> tuple:
    """What a file's record shares with the record of the same file read elsewhere."""
    return (record.seed, record.scene, record.trajectories)


def _same_file(first: Path, second: Path) -> bool:
    """Whether two result paths, each as given where its report ran, may name one file: the
    shorter's parts end the longer's (``results/x/result.json`` read from ``exp/``,
    ``exp/results/x/result.json`` from the folder above, or the absolute path)."""
    short, long = sorted((first.parts, second.parts), key=len)
    return long[len(long) - len(short) :] == short


def merge_records(fresh: list[Record], stored: list[Record]) -> list[Record]:
    """The fresh records (each evaluation once), then each stored one that is neither the same
    evaluation as a record already kept nor read from the same file as a fresh one (its path,
    seed, scene and test episodes)."""
    kept, contents = [], set()
    read_from: dict[tuple, list[Path]] = {}
    for record in fresh:  # a copied result (a setting that repeats the run's own test) once
        read_from.setdefault(_source(record), []).append(record.path)
        if _content(record) not in contents:
            kept.append(record)
            contents.add(_content(record))
    for record in stored:
        paths = read_from.get(_source(record), [])
        content = _content(record)
        if content not in contents and not any(_same_file(record.path, p) for p in paths):
            kept.append(record)
            contents.add(content)
    return kept


def load_all(paths: list[Path], data_root: Path | None = None) -> tuple[list[Record], list[Path]]:
    """The records of the result files below ``paths`` and of the stores among them, merged,
    and the result files that could not be read as one."""
    stores = [p for p in paths if is_store(p)]
    fresh, skipped = load_records([p for p in paths if not is_store(p)], data_root)
    stored = [record for store in stores for record in read_store(store)]
    return merge_records(fresh, stored), skipped
