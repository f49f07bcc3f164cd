"""Every `boresight` command shown in a ```sh block of the README runs and exits 0, and
each scripted run there (``boresight run`` without ``--dry-run``) did what a run in real
time must: it is checked through the JSON report it prints (``--json``, and a ``--log``,
are added where the README's command has none).

The scripted runs take seconds of real time each, so they start together in their own
processes when the module begins; the other commands run one by one meanwhile, in the
README's order, and a command reads what an earlier one wrote only after that one has
been waited for (``boresight plot circle.csv`` comes after the circle run's test).
Commands for real hardware sit in ```text blocks, which this test does not run.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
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


def is_scripted_run(command: str) -> bool:
    """Whether a README command runs a script in real time."""
    return command.startswith("boresight run ") and "--dry-run" not in command


def reported_run(command: str) -> tuple[list[str], str, str | None]:
    """A scripted run's arguments with ``--json`` and a ``--log`` (``<script>.csv``) added
    where missing, its log and its plot (None without ``--plot``)."""
    args = shlex.split(command)[1:]
    if "--json" not in args:
        args.append("--json")
    if "--log" not in args:
        args += ["--log", f"{Path(args[1]).stem}.csv"]
    plot = args[args.index("--plot") + 1] if "--plot" in args else None
    return args, args[args.index("--log") + 1], plot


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
    config/, and what the commands write lands in it."""
    folder = tmp_path_factory.mktemp("readme")
    (folder / "config").symlink_to(ROOT / "config")
    return folder


@pytest.fixture(scope="module")
def scripted_runs(user_folder, background_cli, selected_params
                  ) -> dict[str, subprocess.Popen]:
    """The selected scripted runs, each started in its own process, by README command."""
    return {command: background_cli(*reported_run(command)[0], cwd=user_folder)
            for command in dict.fromkeys(selected_params("command"))
            if is_scripted_run(command)}


@pytest.mark.parametrize("command", readme_commands())
def test_readme_command_runs(command, user_folder, scripted_runs, cli_argv, check_run_report):
    if command in scripted_runs:
        process = scripted_runs[command]
        stdout, stderr = process.communicate(timeout=120)
        returncode = process.returncode
    else:
        result = subprocess.run(cli_argv(*shlex.split(command)[1:]), cwd=user_folder,
                                capture_output=True, text=True, timeout=120)
        returncode, stdout, stderr = result.returncode, result.stdout, result.stderr
    assert returncode == 0, f"{command!r} failed: {stderr.strip()}"
    assert stdout.strip(), f"{command!r} printed nothing"
    if command in scripted_runs:
        _, log, plot = reported_run(command)
        check_run_report(json.loads(stdout), log, plot, cwd=user_folder)
