"""``boresight sim`` as a user runs it: a process that prints its port and serves."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import dynamixel_sdk as sdk
import pytest

from boresight.servo_models import model_by_name

XL330 = model_by_name("XL330-M288")


@contextmanager
def running_sim(*args: str) -> Iterator[subprocess.Popen]:
    """``boresight sim ARGS`` as a child process, killed and reaped whatever happens."""
    process = subprocess.Popen([sys.executable, "-m", "boresight.cli", "sim", *args],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield process
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stdout.close()
        process.stderr.close()


@pytest.mark.parametrize("stop_signal", [signal.SIGTERM, signal.SIGINT])
def test_sim_serves_servo_specs_until_signalled(stop_signal):
    with running_sim("--json", "--timing", "instant", "--servo",
                     "1:XL430-W250:Return_Delay_Time=0", "--servo",
                     "7:1200:pos=100:fw=47:Present_Input_Voltage=49") as process:
        first = json.loads(process.stdout.readline())
        assert first["timing"] == "instant" and first["baud"] == 1_000_000
        assert [(s["id"], s["model_number"]) for s in first["servos"]] == [(1, 1060), (7, 1200)]
        port = sdk.PortHandler(first["port"])
        assert port.openPort()
        try:
            ph = sdk.PacketHandler(2.0)
            assert ph.ping(port, 1) == (1060, sdk.COMM_SUCCESS, 0)
            assert ph.ping(port, 7) == (1200, sdk.COMM_SUCCESS, 0)
            assert ph.read4ByteTxRx(port, 7, XL330.item("Present Position").address)[0] == 100
            voltage = XL330.item("Present Input Voltage").address
            assert ph.read2ByteTxRx(port, 7, voltage)[0] == 49
            assert ph.read1ByteTxRx(port, 7, XL330.item("Firmware Version").address)[0] == 47
        finally:
            port.closePort()
        process.send_signal(stop_signal)
        assert process.wait(10) == 0


def test_sim_defaults_to_the_configured_unit():
    with running_sim() as process:
        line = process.stdout.readline()
        assert line.startswith("virtual bus on /dev/pts/")
        assert "XL430-W250 id 1, XL430-W250 id 2" in line and "realistic" in line
        process.send_signal(signal.SIGTERM)
        assert process.wait(10) == 0


@pytest.mark.parametrize(("args", "message"), [
    (["--servo", "1:XL999"], "unsupported servo model 'XL999'"),
    (["--servo", "1", "--servo", "1"], "duplicate servo ids"),
    (["--servo", "1:Goal_Banana=3"], "not a control-table item"),
    (["--baud", "12345"], "no Dynamixel Baud Rate register value for 12345"),
    # Issue 15 item 11: overrides the servo would not take, refused with the range.
    (["--servo", "1:XL430-W250:Goal_Position=99999999999"],
     "Goal Position = 99999999999 is outside -2147483648..2147483647"),
    (["--servo", "1:XL430-W250:ID=255"], "ID = 255 is outside 0..252"),
    (["--servo", "1:XL430-W250:Baud_Rate=99"], "Baud Rate = 99 is outside 0..7"),
    (["--servo", "1:XL430-W250:Return_Delay_Time=1000"], "Return Delay Time = 1000 is outside"
                                                         " 0..254"),
])
def test_sim_rejects_bad_arguments_in_one_line(args, message):
    result = subprocess.run([sys.executable, "-m", "boresight.cli", "sim", *args],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 1
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
