"""Suite-wide fixtures: every test must close the ports and processes it opened."""

from __future__ import annotations

import multiprocessing
import os
import time

import pytest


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


# -- units (imported here, not at the top: the block stays apart from the port fixtures) --


@pytest.fixture(scope="session")
def default_unit():
    """The default config's pan-tilt unit (offsets, +-170 deg pan, -60..85 deg tilt)."""
    from boresight import config
    from boresight.unit import pantilt_from_settings

    return pantilt_from_settings(config.load(None))


@pytest.fixture(scope="session")
def wide_unit():
    """A general unit: tilted and moved mount, all three offsets, tilt up to 89.5 deg
    (where the pan speed per unit boresight speed reaches 1/sin(0.5 deg))."""
    import math

    import numpy as np

    from boresight import geometry
    from boresight.kinematics import PanTilt

    return PanTilt(
        world_from_mount=geometry.transform_from(geometry.matrix_from_rpy([0.1, -0.2, 0.7]),
                                                 [0.3, -0.1, 1.2]),
        tilt_axis_in_pan=np.array([0.01, 0.0, 0.05]),
        boresight_in_tilt=np.array([0.04, 0.01, 0.02]),
        pan_limits=(-3.1, 3.1), tilt_limits=(-1.2, math.radians(89.5)))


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
