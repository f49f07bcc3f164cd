"""Suite-wide fixtures: every test must close the ports and processes it opened."""

from __future__ import annotations

import multiprocessing
import os
import time

import pytest

# Port "sim" starts a fresh virtual bus in every test, even while the developer runs a
# `boresight sim --detach` unit (subprocesses inherit this).
os.environ["BORESIGHT_SIM_ATTACH"] = "0"


def _open_ttys() -> set[str]:
    """Targets of this process's open file descriptors that are ttys or ptys."""
    found = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(("/dev/pts", "/dev/ptmx", "/dev/tty")):
            found.add(f"{fd}->{target}")
    return found


def _children() -> set[int]:
    """PIDs of live child processes of this process."""
    pid = os.getpid()
    kids = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as file:
                fields = file.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            kids.add(int(entry))
    return kids


@pytest.fixture(autouse=True)
def no_leaked_ports_or_processes():
    """Fail a test that leaves a pty/serial fd or a child process behind."""
    ttys_before, kids_before = _open_ttys(), _children()
    yield
    deadline = time.monotonic() + 2.0
    while True:
        multiprocessing.active_children()  # reap finished multiprocessing children
        leaked_ttys = _open_ttys() - ttys_before
        leaked_kids = _children() - kids_before
        if not (leaked_ttys or leaked_kids) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not leaked_ttys, f"test left ports open: {sorted(leaked_ttys)}"
    assert not leaked_kids, f"test left child processes running: {sorted(leaked_kids)}"
