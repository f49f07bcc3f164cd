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


# -- the loop: shared factories of the ticker, controller, tracking and script tests


class FakeClock:
    """A monotonic clock that moves only when slept on, worked on or read.

    ``overshoot_s`` models time.sleep waking late; every read costs ``read_cost_s``
    so a spin loop on it terminates.
    """

    def __init__(self, overshoot_s: float = 0.0, read_cost_s: float = 1e-7):
        self.now = 1000.0
        self.overshoot_s = overshoot_s
        self.read_cost_s = read_cost_s
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        self.now += self.read_cost_s
        return self.now

    def sleep(self, duration_s: float) -> None:
        self.sleeps.append(duration_s)
        self.now += duration_s + self.overshoot_s

    def work(self, duration_s: float) -> None:
        self.now += duration_s


class TickRecorder:
    """An ``on_tick`` hook that keeps every record (and can interrupt at a tick)."""

    def __init__(self, interrupt_at: int | None = None):
        self.records = []
        self.interrupt_at = interrupt_at

    def __call__(self, record):
        self.records.append(record)
        if len(self.records) == self.interrupt_at:
            raise KeyboardInterrupt

    @property
    def sent(self):
        """The goal ticks of every tick that wrote, shape (writes, 2)."""
        import numpy as np

        return np.array([r.goal_ticks for r in self.records if r.wrote]).reshape(-1, 2)


def _instant_settings(**sections):
    """The packaged unit with ``instant`` bus timing and section overrides
    (``controller={"rate_hz": 200.0}``)."""
    from pathlib import Path

    from boresight import config

    packaged = Path(config.__file__).parent / "data" / "pantilt.toml"
    data = config.tomllib.loads(packaged.read_text())
    data["sim"]["timing"] = "instant"
    for section, values in sections.items():
        data.setdefault(section, {}).update(values)
    return config.from_dict(data, "test")


def _make_controller(settings, driver, pantilt, **loop_options):
    """A Controller on ``settings``' options; ``loop_options`` as Controller takes them
    (``clock``, ``sleep``, ``log``, ``on_tick``)."""
    from boresight.controller import Controller
    from boresight.unit import controller_options_from_settings

    return Controller(controller_options_from_settings(settings), driver, pantilt,
                      **loop_options)


@pytest.fixture
def fake_clock():
    """The :class:`FakeClock` class: call it for a clock (``fake_clock(overshoot_s=3e-4)``)."""
    return FakeClock


@pytest.fixture
def tick_recorder():
    """The :class:`TickRecorder` class: call it for an ``on_tick`` hook."""
    return TickRecorder


@pytest.fixture
def instant_settings():
    """A factory of the packaged unit's settings with instant bus timing and overrides."""
    return _instant_settings


@pytest.fixture
def make_controller():
    """A factory of controllers: ``make_controller(settings, driver, pantilt, **options)``."""
    return _make_controller


@pytest.fixture
def write_script(tmp_path):
    """A factory: write dedented TOML ``text`` to ``folder / name`` (default the test's
    tmp_path, ``s.toml``) and return the path."""
    import textwrap

    def write(text: str, name: str = "s.toml", folder=None):
        path = (tmp_path if folder is None else folder) / name
        path.write_text(textwrap.dedent(text))
        return path

    return write
