"""The port: the USB latency timer of an adapter, and the port handler's two hooks
(how the port is opened, which clock times a reply)."""

from __future__ import annotations

import logging

import pytest
import serial
from serial.urlhandler.protocol_loop import Serial as LoopSerial

from boresight import dynamixel
from boresight.errors import BusError, BusTimeout


def test_latency_warning_once_for_a_slow_ftdi_adapter(tmp_path, caplog):
    for tty, latency_ms in (("ttyUSB0", 16), ("ttyUSB1", 1)):
        (tmp_path / tty).mkdir()
        (tmp_path / tty / "latency_timer").write_text(f"{latency_ms}\n")
    assert dynamixel.latency_timer_ms("/dev/ttyUSB0", str(tmp_path)) == 16
    assert dynamixel.latency_timer_ms("/dev/pts/3", str(tmp_path)) is None
    with caplog.at_level(logging.WARNING, logger="boresight.dynamixel"):
        assert dynamixel.warn_latency_timer("/dev/ttyUSB0", str(tmp_path))
        assert not dynamixel.warn_latency_timer("/dev/ttyUSB0", str(tmp_path))
        assert not dynamixel.warn_latency_timer("/dev/ttyUSB1", str(tmp_path))
    assert len(caplog.records) == 1
    assert "latency timer is 16 ms" in caplog.text and "echo 1 | sudo tee" in caplog.text


class SilentLine(LoopSerial):
    """pyserial's loop:// with the echo cut: a bus where nobody answers."""

    def write(self, data):
        return len(data)


class FakeClock:
    """Advances 1 ms each time it is read."""

    def __init__(self, start_s: float = 100.0):
        self.now_s = start_s

    def __call__(self) -> float:
        self.now_s += 1e-3
        return self.now_s


def test_the_port_opens_through_the_hook_and_times_replies_on_the_given_clock():
    opened = []

    def open_silent(**kwargs):
        opened.append(kwargs)
        return SilentLine("loop://", baudrate=kwargs["baudrate"], timeout=kwargs["timeout"])

    clock = FakeClock()
    link = dynamixel.PortLink("silent", reply_margin_ms=5.0, open_serial=open_silent,
                              clock_s=clock)
    with dynamixel.Bus(link, 1_000_000) as bus:
        assert opened == [{"port": "silent", "baudrate": 1_000_000, "bytesize": 8, "timeout": 0}]
        assert bus.port_handler.getCurrentTime() == pytest.approx(clock.now_s * 1000.0)
        started_s = clock.now_s
        with pytest.raises(BusTimeout, match=r"^ping: no reply from servo 1 on silent at"):
            bus.ping(1, "servo 1")
        # The SDK waited out the reply's wire time plus the 5 ms margin on the fake clock.
        waited_ms = (clock.now_s - started_s) * 1000.0
        assert 5.0 < waited_ms < 8.0


def test_a_port_without_a_file_descriptor_still_speaks():
    # loop:// echoes the instruction back: the SDK takes it for a corrupt reply.
    def open_loop(**kwargs):
        return serial.serial_for_url("loop://", baudrate=kwargs["baudrate"], timeout=0)

    with dynamixel.Bus(dynamixel.PortLink("loop", 5.0, open_serial=open_loop), 1_000_000) as bus:
        with pytest.raises(BusError, match="ping: corrupt or incomplete reply from servo 1"):
            bus.ping(1, "servo 1")
        assert not bus.port_handler.is_using
