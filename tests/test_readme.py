"""Every `boresight` command shown in a ```sh block of the README runs and exits 0.

Commands for real hardware sit in ```text blocks, which this test does not run.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    """The ``boresight ...`` lines of the README's ```sh blocks, in order."""
    text = (ROOT / "README.md").read_text()
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            line = line.split(" #")[0].strip()
            if line.startswith("boresight "):
                commands.append(line)
    return commands


def test_readme_quick_start_has_install_main_job_and_tests():
    text = (ROOT / "README.md").read_text()
    quick_start = re.search(r"## Quick start\n(.*?)\n## ", text, flags=re.S).group(1)
    block = re.search(r"```sh\n(.*?)```", quick_start, flags=re.S).group(1).splitlines()
    assert block[0] == 'python -m pip install -e ".[dev]"'
    assert block[1].startswith("boresight ")
    assert block[2] == "python -m pytest"


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory):
    """One scratch folder for all README commands, in order, as a user would run them
    (a later command may read a log an earlier one wrote); it sees the repository's
    config/ and tests/ (its test data), and what the commands write lands in it."""
    folder = tmp_path_factory.mktemp("readme")
    (folder / "config").symlink_to(ROOT / "config")
    (folder / "tests").symlink_to(ROOT / "tests")
    return folder


@pytest.mark.parametrize("command", readme_commands())
def test_readme_command_runs(command, user_folder):
    argv = [sys.executable, "-m", "boresight.cli", *shlex.split(command)[1:]]
    result = subprocess.run(argv, cwd=user_folder, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f"{command!r} failed: {result.stderr.strip()}"
    assert result.stdout.strip(), f"{command!r} printed nothing"
