"""Signals at any moment of a verb, once or twice, and numbers that look like options."""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
import textwrap

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from boresight import cli

# Runs one verb in a fresh process while a thread sends it signals: the first at a
# delay from when main() handles signals (landing wherever the verb is then: importing
# verbs, parsing, connecting, moving), each later one at a delay after the one before was handled
# (landing in the unwinding the first one started). Signals pending at once would be
# handled in signal-number order, not in the order sent.
_RUNNER = textwrap.dedent("""
    import os, signal, sys, threading, time
    from boresight import cli
    plan = [(float(d), int(s)) for d, s in (x.split(":") for x in sys.argv[1].split(","))]
    handled = threading.Event()
    first_signal = cli._FirstSignal.__call__
    def seen(self, signum, frame):
        try:
            first_signal(self, signum, frame)
        finally:
            handled.set()
    cli._FirstSignal.__call__ = seen
    def send():
        while not isinstance(signal.getsignal(signal.SIGINT), cli._FirstSignal):
            time.sleep(1e-4)  # until main() handles signals: before that, Python's defaults
        for delay_s, signum in plan:
            time.sleep(delay_s)
            handled.clear()
            os.kill(os.getpid(), signum)
            handled.wait(10.0)
    threading.Thread(target=send, daemon=True).start()
    sys.exit(cli.main(sys.argv[2:]))
""")

INT, TERM = int(signal.SIGINT), int(signal.SIGTERM)


def _run_with_signals(plan, argv, timeout_s=60.0):
    spec = ",".join(f"{delay_s}:{signum}" for delay_s, signum in plan)
    return subprocess.run([sys.executable, "-c", _RUNNER, spec, *argv], capture_output=True,
                          text=True, timeout=timeout_s)


def _check_log(path):
    """A log, if one was started, is whole: a header and complete rows, newline-ended."""
    if not path.exists() or path.stat().st_size == 0:
        return
    text = path.read_text()
    rows = list(csv.reader(text.splitlines()))
    assert text.endswith("\n") and rows[0][0] == "t_s"
    assert all(len(row) == len(rows[0]) for row in rows)


@pytest.mark.parametrize("plan", [
    [(0.0, INT)],                  # while the verbs import
    [(0.0, TERM)],
    [(0.3, INT)],                  # connecting or moving
    [(0.8, TERM), (0.0, INT)],     # SIGINT right after SIGTERM: still 143
    [(0.8, INT), (0.002, INT)],    # a second Ctrl-C during the unwind
    [(0.8, TERM), (0.001, TERM), (0.001, INT)],
], ids=["int-at-import", "term-at-import", "int-early", "term-then-int", "int-int",
        "term-term-int"])
def test_a_signal_at_any_moment_ends_with_its_exit_code_and_one_line(tmp_path, plan):
    log = tmp_path / "aim.csv"
    result = _run_with_signals(plan, ["aim", "--pan", "120", "--speed", "60",
                                      "--log", str(log)])
    first = plan[0][1]
    if result.returncode == 0:  # the whole move ran before the first signal
        pytest.fail(f"the move finished before the signal at {plan[0][0]} s: {result}")
    expected = cli.EXIT_TERMINATED if first == TERM else cli.EXIT_INTERRUPTED
    word = "terminated" if first == TERM else "interrupted"
    assert result.returncode == expected, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].endswith(f": {word}"), result.stderr
    assert lines[0] in (f"boresight: {word}", f"boresight aim: {word}")
    _check_log(log)


@settings(max_examples=40, deadline=None)
@given(mantissa=st.floats(min_value=0.001, max_value=9.0, allow_nan=False),
       exponent=st.integers(min_value=-3, max_value=2), upper=st.booleans())
def test_negative_numbers_in_exponent_form_are_numbers(mantissa, exponent, upper):
    text = f"-{mantissa:.3f}{'E' if upper else 'e'}{exponent}"
    args = cli.build_parser().parse_args(["solve", text, "0", "0", "--near", text, text])
    assert args.x == float(text) and args.near == [float(text), float(text)]
