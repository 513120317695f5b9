"""The README's commands and the CI entry point stay in step."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    return re.findall(r"```bash\n(.+?)\n```", (ROOT / "README.md").read_text())


def test_readme_opens_with_the_two_setup_commands():
    main_job, tests = _readme_commands()[:2]
    assert "configs/quickstart.yaml" in main_job and "torch==2.13.0" in main_job
    assert tests.endswith("pytest") and "torch==2.13.0" in tests


def test_ci_runs_the_readme_test_command():
    tests = _readme_commands()[1]
    assert tests in (ROOT / ".ci" / "run").read_text().splitlines()
