"""Fuzzing: random and mutated byte streams never crash the bus, and it answers after."""

from __future__ import annotations

import time

import dynamixel_sdk as sdk
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from boresight import config
from boresight.codes import Instruction
from boresight.servo_models import model_by_name
from boresight.sim import VirtualBus, protocol
from boresight.sim.bus import INSTANT_BYTE_GAP_S
from boresight.sim.engine import Engine
from boresight.sim.protocol import PacketParser
from boresight.sim.servo import Servo

XL430 = model_by_name("XL430-W250")
SERVOS = tuple(config.SimServoSettings(i, XL430) for i in (1, 2))

VALID = [
    protocol.instruction_packet(1, Instruction.PING),
    protocol.instruction_packet(1, Instruction.READ, b"\x84\x00\x04\x00"),
    protocol.instruction_packet(2, Instruction.WRITE, b"\x40\x00\x01"),
    protocol.instruction_packet(1, Instruction.WRITE, b"\x74\x00\xff\xff\xfd\x00"),
    protocol.instruction_packet(1, Instruction.REG_WRITE, b"\x74\x00\x00\x08\x00\x00"),
    protocol.instruction_packet(0xFE, Instruction.ACTION),
    protocol.instruction_packet(2, Instruction.REBOOT),
    protocol.instruction_packet(1, Instruction.CLEAR, bytes([1, 0x44, 0x58, 0x4C, 0x22])),
    protocol.instruction_packet(2, Instruction.FACTORY_RESET, b"\x02"),
    protocol.instruction_packet(0xFE, Instruction.SYNC_READ, b"\x84\x00\x04\x00\x01\x02"),
    protocol.instruction_packet(0xFE, Instruction.FAST_SYNC_READ, b"\x70\x00\x18\x00\x02\x01"),
    protocol.instruction_packet(0xFE, Instruction.SYNC_WRITE,
                                b"\x74\x00\x04\x00\x01\x00\x08\x00\x00\x02\x00\x04\x00\x00"),
    protocol.instruction_packet(0xFE, Instruction.BULK_READ,
                                b"\x01\x84\x00\x04\x00\x02\x00\x00\x92\x00"),
    protocol.instruction_packet(0xFE, Instruction.FAST_BULK_READ,
                                b"\x01\x84\x00\x04\x00\x02\x46\x00\x01\x00"),
    protocol.instruction_packet(0xFE, Instruction.BULK_WRITE, b"\x01\x41\x00\x01\x00\x01"),
]


@st.composite
def mutated(draw) -> bytes:
    """A valid packet with bytes flipped, inserted, deleted or cut off."""
    packet = bytearray(draw(st.sampled_from(VALID)))
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "truncate"]))
        index = draw(st.integers(0, max(0, len(packet) - 1)))
        if op == "flip" and packet:
            packet[index] ^= draw(st.integers(1, 255))
        elif op == "insert":
            packet.insert(index, draw(st.integers(0, 255)))
        elif op == "delete" and packet:
            del packet[index]
        elif op == "truncate":
            del packet[index:]
    return bytes(packet)


chunks = st.lists(st.one_of(st.binary(max_size=64), mutated(), st.sampled_from(VALID)),
                  max_size=12)


@settings(max_examples=400, deadline=None)
@given(chunks)
def test_streams_never_crash_the_engine_and_it_answers_after(stream):
    now = [0.0]
    engine = Engine(config.SimSettings(servos=SERVOS, timing="instant"), clock=lambda: now[0])
    parser = PacketParser()
    for chunk in stream:
        now[0] += 1e-4
        for packet in parser.feed(chunk, now[0]):
            engine.handle(packet)
    now[0] += 1.0  # longer than the byte-to-byte time: a half packet is dropped
    for servo in engine.servos:
        ping = protocol.instruction_packet(servo.id, Instruction.PING)
        (packet,) = parser.feed(ping, now[0])
        replies = [r.data for r in engine.handle(packet)]
        assert replies == [protocol.status_packet(servo.id, servo.error_byte(),
                                                  servo.ping_params())]


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(garbage=st.lists(st.one_of(st.binary(min_size=1, max_size=200), mutated()), min_size=1,
                        max_size=4))
def test_garbage_on_the_pty_then_the_sdk_is_answered(garbage):
    with VirtualBus(config.SimSettings(servos=SERVOS, timing="instant")) as bus:
        raw = serial.Serial(bus.port, 1_000_000, timeout=0)
        try:
            for chunk in garbage:
                raw.write(chunk)
            time.sleep(1.5 * INSTANT_BYTE_GAP_S)  # let the bus give up on a half packet
        finally:
            raw.close()
        port = sdk.PortHandler(bus.port)
        assert port.openPort()
        try:
            ph = sdk.PacketHandler(2.0)
            assert bus.alive
            assert [ph.ping(port, i) for i in (1, 2)] == [(1060, sdk.COMM_SUCCESS, 0)] * 2
        finally:
            port.closePort()


@settings(max_examples=300, deadline=None)
@given(address=st.integers(0, 700), data=st.binary(min_size=0, max_size=12),
       torque=st.booleans())
def test_a_refused_write_changes_nothing(address, data, torque):
    servo = Servo(XL430, 1, clock=lambda: 5.0)
    servo.set("Torque Enable", int(torque))
    before = bytes(servo.memory.data)
    error = servo.write(address, data)
    if error:
        assert bytes(servo.memory.data) == before and servo.goal_log == []
    else:
        assert servo.read(address, len(data)) == (0, data)
