"""User errors in one line: :class:`UsageError`, and explanations of LightningCLI /
jsonargparse errors (an unknown key is named with the nearest valid key, a bad value with what
was expected)."""

from __future__ import annotations

import difflib
import inspect
import re
from collections.abc import Sequence
from pathlib import Path

from lit_attention.policy import import_class

LIGHTNING_COMMANDS = ("fit", "validate", "test")
"""The LightningCLI subcommands, which ``lit-attention`` and ``lightning`` hand over to it.
LightningCLI's ``predict`` is not among them: the DataModules have no predict split, and a
policy's predictions are its closed-loop actions (``lit-attention evaluate``)."""


class UsageError(Exception):
    """A user-facing error reported as one line."""


class ExperimentError(RuntimeError):
    """A run of a grid or a plan that failed; the message says which and where to look.
    Here, not beside the grid, so that reporting any error imports no Lightning."""


_CLASS_OPTION = re.compile(
    r"Problem with given class_path '([\w.]+)':\s*Option '(\w+)' is not accepted"
)
_UNRECOGNISED = re.compile(r"unrecognized arguments: --([\w.]+)")
_NOT_ACCEPTED = re.compile(r"does not accept option '([\w.]+)'")
_GROUP_NOT_ACCEPTED = re.compile(r"Group '(\w+)' does not accept option '(\w+)'")  # in-process
_TYPE = re.compile(r"Parser key \"([\w.]+)\":\s*(Expected a [^\n]+)")
_UNION = re.compile(
    r"Parser key \"([\w.]+)\":\s*Does not validate against any of the Union subtypes\s*"
    r"Subtypes: \[([^\]]*)\].*?Given value: ([^\n]+)",
    re.S,
)
_SECTIONS = {"trainer": "lightning.pytorch.Trainer"}


def _parameters(class_path: str) -> list[str]:
    try:
        cls = import_class(class_path)
    except ValueError:
        return []
    return [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "kwargs")]


def _unknown(owner: str, key: str, candidates: list[str]) -> str:
    close = difflib.get_close_matches(key, candidates, n=1)
    hint = f"did you mean {close[0]!r}?" if close else f"valid keys: {', '.join(candidates)}"
    return f"unknown key '{owner}.{key}'; {hint}"


def _config_section(class_path: str) -> str:
    """Where a class's arguments stand in a config: ``model``, ``data``, or its class name
    (a callback's, whose list has no key to name)."""
    if class_path.startswith("lit_attention.models."):
        return "model"
    if class_path.startswith("datamodules."):
        return "data"
    return class_path.rsplit(".", 1)[-1]


def _unknown_dotted(dotted: str) -> str | None:
    section, _, rest = dotted.partition(".")
    key = rest.rsplit(".", 1)[-1]
    if section in _SECTIONS and "." not in rest:
        return _unknown(section, key, _parameters(_SECTIONS[section]))
    return None


def explain(error: BaseException) -> str | None:
    """A one-line message for a config error that has a better one, else ``None``."""
    text = str(error)
    if match := _CLASS_OPTION.search(text):
        path, key = match.groups()
        return _unknown(_config_section(path), key, _parameters(path))
    if (match := _GROUP_NOT_ACCEPTED.search(text)) and (
        message := _unknown_dotted(".".join(match.groups()))
    ):
        return message
    for pattern in (_UNRECOGNISED, _NOT_ACCEPTED):
        if (match := pattern.search(text)) and (message := _unknown_dotted(match.group(1))):
            return message
    if match := _TYPE.search(text):
        key, expected = match.groups()
        return f"{key}: {expected.strip()}"
    if match := _UNION.search(text):
        key, subtypes, given = match.groups()
        types = [t for t in re.findall(r"<class '([\w.]+)'>", subtypes) if t != "NoneType"]
        return f"{key}: expected {' or '.join(types)}, got {given.strip()!r}"
    return None


def one_line(error: BaseException) -> str:
    """The line of an error message that names the problem.

    jsonargparse wraps a constructor's ``ValueError`` in a report over every type of a Union
    ("Does not validate against any of the Union subtypes ... - <ours> - Expected NoneType");
    the constructor's own message is the useful one.
    """
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    causes = [line[2:] for line in lines if line.startswith("- ") and "NoneType" not in line]
    return causes[0] if causes else (lines[0] if lines else type(error).__name__)


def config_error_line(error: BaseException, argv: Sequence[str] = ()) -> str:
    """One line for a LightningCLI error; an unknown key gets the nearest valid one, a YAML
    file that does not parse (among ``argv``'s ``--config`` files) its name and line."""
    if "Problems parsing config" in str(error) and (broken := _broken_config(argv)):
        return broken
    message = explain(error) or one_line(error)
    if message.startswith("unknown key '") and (where := _file_with_key(argv, message)):
        message += f" (in {where})"
    return message


def _config_files(argv: Sequence[str]) -> list[Path]:
    paths = [b for a, b in zip(argv, argv[1:], strict=False) if a == "--config"]
    paths += [a.removeprefix("--config=") for a in argv if a.startswith("--config=")]
    return [Path(p) for p in paths if Path(p).is_file()]


def _file_with_key(argv: Sequence[str], message: str) -> Path | None:
    """The last ``--config`` file of ``argv`` that sets the unknown key (a later file wins)."""
    import yaml

    key = message.split("'")[1].rsplit(".", 1)[-1]

    def holds(node: object) -> bool:
        if isinstance(node, dict):
            return key in node or any(holds(v) for v in node.values())
        return isinstance(node, list) and any(holds(v) for v in node)

    found = None
    for path in _config_files(argv):
        try:
            found = path if holds(yaml.safe_load(path.read_text())) else found
        except yaml.YAMLError:
            continue
    return found


def _broken_config(argv: Sequence[str]) -> str | None:
    """The first ``--config`` file of ``argv`` that is not valid YAML, with the problem."""
    import yaml

    for path in _config_files(argv):
        try:
            yaml.safe_load(path.read_text())
        except yaml.YAMLError as error:
            mark = getattr(error, "problem_mark", None)
            where = f", line {mark.line + 1}" if mark else ""
            problem = getattr(error, "problem", None) or str(error).splitlines()[0]
            return f"the config {path} is not valid YAML{where}: {problem}"
    return None
