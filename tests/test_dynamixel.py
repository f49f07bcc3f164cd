"""The driver: connect, identify, configure, goals and status through dynamixel-sdk
on the virtual bus (a real pty), wired by the composition root.

The codec (rad <-> ticks, limits) is in ``test_dynamixel_codec.py``, the bus and
port in ``test_dynamixel_bus.py`` and ``test_dynamixel_port.py``; fault handling
and the torque policy in ``test_dynamixel_faults.py``; ``test_dynamixel_hardware.py``
re-runs the end-to-end checks on a real port.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from boresight import config, dynamixel
from boresight.errors import BusError, ConfigError, UnreachableTarget
from boresight.servo_models import MODELS
from boresight.sim import VirtualBus
from boresight.unit import driver_from_settings

WRITE, SYNC_READ, FAST_SYNC_READ, SYNC_WRITE = 0x03, 0x82, 0x8A, 0x83


def make_settings(pan: dict | None = None, tilt: dict | None = None, bus: dict | None = None,
                  sim: dict | None = None) -> config.Settings:
    """A unit on the virtual bus in instant timing; dicts override TOML keys."""
    return config.from_dict({
        "joints": {"pan": {"id": 1, "min_deg": -170.0, "max_deg": 170.0, **(pan or {})},
                   "tilt": {"id": 2, "min_deg": -60.0, "max_deg": 85.0, **(tilt or {})}},
        "bus": bus or {},
        "sim": {"timing": "instant", **(sim or {})},
    }, "test.toml")


def settle(driver: dynamixel.Driver, timeout_s: float = 10.0) -> dynamixel.PresentState:
    """Read until both servos stand at their last goals (the servos move in real time)."""
    deadline = time.monotonic() + timeout_s
    while True:
        state = driver.read_present()
        at_goal = np.array_equal(state.position_ticks, driver.last_goal_ticks)
        if (at_goal and not state.moving.any()) or time.monotonic() > deadline:
            return state
        time.sleep(0.01)


def writes(bus: VirtualBus, servo_id: int) -> list[tuple[int, int]]:
    """(address, first data byte) of every Write instruction ``servo_id`` received."""
    return [(int.from_bytes(p[:2], "little"), p[2]) for _, i, ins, p in bus.instruction_log()
            if i == servo_id and ins == WRITE]


# -- on the virtual bus ------------------------------------------------------------------

def _unconfigured(model: str, firmware: int = 52) -> dict:
    """A [[sim.servos]] entry far from what the driver wants, torque on."""
    return {"model": model, "fw": firmware, "Return_Delay_Time": 250, "Drive_Mode": 5,
            "Operating_Mode": 1, "Status_Return_Level": 1, "Profile_Velocity": 50,
            "Torque_Enable": 1}


@pytest.mark.parametrize("model", [m.name for m in MODELS])
def test_connect_identify_configure_each_model(model):
    servos = [{"id": 1, **_unconfigured(model)}, {"id": 2, **_unconfigured(model)}]
    settings = make_settings(pan={"model": model}, tilt={"model": model},
                             sim={"servos": servos})
    with VirtualBus(settings.sim, settings.bus.baud) as bus:
        with driver_from_settings(settings, bus.port) as driver:
            assert driver.firmware == (52, 52) and driver.fast_read
            assert driver.torque_on == (True, True)
        expected = {"Operating Mode": 3, "Drive Mode": 0, "Return Delay Time": 0,
                    "Min Position Limit": int(driver.min_ticks[0]),
                    "Max Position Limit": int(driver.max_ticks[0]), "Status Return Level": 2,
                    "Profile Velocity": 0, "Profile Acceleration": 0, "Torque Enable": 1}
        assert {k: bus.read_register(1, k) for k in expected} == expected
        # Tilt -60..85 deg: the ticks inside (-60 deg is 1365.33 ticks, so 1366 on).
        assert (bus.read_register(2, "Min Position Limit"),
                bus.read_register(2, "Max Position Limit")) == (1366, 3015)
        model = driver.joints[0].model
        torque, level = (model.item(n).address for n in ("Torque Enable", "Status Return Level"))
        log = writes(bus, 1)
        eeprom = [i for i, (address, _) in enumerate(log) if address < torque]
        # Replies first (level 2), then torque off, the EEPROM writes (mode, drive mode,
        # return delay, both position limits in one), torque back on.
        assert log[:2] == [(level, 2), (torque, 0)] and log[-1] == (torque, 1)
        assert eeprom == [2, 3, 4, 5] and len(log) == 8
        bus.clear_logs()
        with driver_from_settings(settings, bus.port):
            pass
        assert writes(bus, 1) == [] and writes(bus, 2) == []  # nothing differs any more


def test_old_firmware_reads_with_sync_read():
    servos = [{"id": 1, "model": "XL330-M288", "fw": 45}, {"id": 2, "model": "XL330-M288"}]
    settings = make_settings(pan={"model": "XL330-M288"}, tilt={"model": "XL330-M288"},
                             sim={"servos": servos})
    with driver_from_settings(settings, "sim") as driver:
        assert not driver.fast_read
        driver.link.sim.clear_logs()
        state = driver.read_present()
        assert state.position_ticks.tolist() == [2048, 2048]
        assert [ins for *_, ins, _ in driver.link.sim.instruction_log()] == [SYNC_READ]


def test_servo_profile_from_joint_limits():
    settings = make_settings(pan={"max_speed_deg_s": 90.0, "max_accel_deg_s2": 360.0},
                             bus={"servo_profile": "servo"})
    with driver_from_settings(settings, "sim") as driver:
        # 90 deg/s = 15 rpm = 65.5 units of 0.229 rpm; 360 deg/s^2 = 1 rev/s^2
        # = 3600 rev/min^2 = 16.8 units of 214.577 rev/min^2.
        assert driver.link.sim.read_register(1, "Profile Velocity") == 66
        assert driver.link.sim.read_register(1, "Profile Acceleration") == 17


def test_model_mismatch_names_the_config_key():
    settings = make_settings(sim={"servos": [{"id": 1, "model": "XM430-W350"},
                                             {"id": 2, "model": "XL430-W250"}]})
    with pytest.raises(ConfigError, match=r"joints\.pan\.model: servo 1 \(pan\) is a "
                                          r"XM430-W350 \(1020\), the config says XL430-W250"), \
            driver_from_settings(settings, "sim"):
        pass


def test_unsupported_model_is_a_clear_error():
    settings = make_settings(sim={"servos": [{"id": 1, "Model_Number": 1234}, {"id": 2}]})
    with pytest.raises(ConfigError, match=r"servo 1 \(pan\) is model number 1234, which "
                                          r"boresight does not support"), \
            driver_from_settings(settings, "sim"):
        pass


def test_goals_reach_the_servos_as_expected_ticks():
    settings = make_settings(
        pan={"zero_ticks": 1000, "direction": -1, "min_deg": -60.0, "max_deg": 60.0},
        tilt={"zero_ticks": 3000, "direction": 1, "min_deg": -90.0, "max_deg": 80.0})
    with driver_from_settings(settings) as driver:  # bus.port defaults to "sim"
        assert driver.link.sim is not None
        for angles_deg in ([45.0, 10.0], [-30.0, -90.0], [0.0, 0.0]):
            sent = driver.write_goals(np.radians(angles_deg))
            state = settle(driver)
            assert state.position_ticks.tolist() == sent.tolist()
            assert np.allclose(state.position_rad, np.radians(angles_deg), atol=math.pi / 4096)
            assert state.hardware_error.tolist() == [0, 0]
        assert driver.link.sim.goal_log(1) == [488, 1341, 1000]
        assert driver.link.sim.goal_log(2) == [3114, 1976, 3000]
        assert driver.retries_spent == 0


def test_velocity_and_moving_come_back_with_the_joint_sign():
    settings = make_settings(pan={"direction": -1}, bus={"servo_profile": "servo"},
                             sim={"timing": "realistic"})
    with driver_from_settings(settings, "sim") as driver:
        driver.write_goals(np.radians([90.0, 0.0]))
        time.sleep(0.05)  # let the servo's profile get going (nothing timed is asserted)
        state = driver.read_present()
        assert state.moving.tolist() == [True, False]
        assert state.velocity_rad_s[0] > 0 and state.velocity_rad_s[1] == 0
        assert state.position_ticks[0] < 2048  # direction -1: positive angle, fewer ticks


def test_out_of_limit_goal_never_reaches_the_bus():
    with driver_from_settings(make_settings(), "sim") as driver:
        driver.link.sim.clear_logs()
        for angles in ([0.0, math.radians(86.0)], [math.radians(-171.0), 0.0], [math.inf, 0]):
            with pytest.raises(UnreachableTarget):
                driver.write_goals(angles)
        assert driver.link.sim.instruction_log() == []
        assert driver.link.sim.goal_log(1) == [] and driver.link.sim.goal_log(2) == []


def test_extended_position_mode_on_the_bus():
    settings = make_settings(pan={"min_deg": -200.0, "max_deg": 200.0},
                             sim={"servos": [{"id": 1, "pos": -100}, {"id": 2}]})
    with driver_from_settings(settings, "sim") as driver:
        assert driver.link.sim.read_register(1, "Operating Mode") == 4
        driver.write_goals(np.radians([-190.0, 0.0]))
        assert settle(driver).position_ticks.tolist() == [-114, 2048]
        assert driver.link.sim.goal_log(1) == [-114]


def test_extended_position_mode_refuses_a_count_outside_the_limits():
    # Powered up (as the servo counts) a turn beyond +200 deg: refused before torque on.
    settings = make_settings(pan={"min_deg": -200.0, "max_deg": 200.0},
                             sim={"servos": [{"id": 1, "pos": 2048 + 4096}, {"id": 2}]})
    with VirtualBus(settings.sim, settings.bus.baud) as bus:
        with pytest.raises(UnreachableTarget, match=r"^servo 1 \(pan\) counts 6144 ticks "
                           r"\(360\.0 deg\), outside the pan limits \[-200, 200\] deg by "
                           r"160\.0 deg: .*servo's first \(0\.\.4095 ticks\)") as info, \
                driver_from_settings(settings, bus.port):
            pass
        assert info.value.joint == "pan"
        assert [bus.read_register(i, "Torque Enable") for i in (1, 2)] == [0, 0]
        assert bus.goal_log(1) == []


@pytest.mark.parametrize("fast_read", [True, False])
def test_read_data_that_looks_like_a_packet_header(fast_read):
    # Fast Sync Read replies come unstuffed; Sync Read status packets stuffed.
    with driver_from_settings(make_settings(bus={"fast_read": fast_read}), "sim") as driver:
        assert driver.fast_read == fast_read
        # Present PWM = -1 and Present Load = -515 put FF FF FD FD in the reply.
        driver.link.sim.write_register(1, "Present PWM", -1)
        driver.link.sim.write_register(1, "Present Load", -515)
        driver.write_goals(np.radians([10.0, 0.0]))
        assert settle(driver).position_ticks.tolist() == [2162, 2048]
        assert driver.link.sim.read_register(1, "Present Load") == -515
        assert driver.retries_spent == 0


def test_status_reads_temperature_voltage_and_torque():
    settings = make_settings(sim={"servos": [
        {"id": 1, "Present_Input_Voltage": 119, "Present_Temperature": 41, "pos": 2560},
        {"id": 2}]})
    with driver_from_settings(settings, "sim", configure=False) as driver:
        pan, tilt = driver.read_status()
        assert (pan.position_ticks, pan.temperature_c, pan.voltage_v) == (2560, 41, 11.9)
        assert pan.position_rad == pytest.approx(math.pi / 4)
        assert not pan.torque_on and tilt.hardware_error == 0
        assert writes(driver.link.sim, 1) == []  # status only reads


def test_port_errors_are_one_line_bus_errors():
    with pytest.raises(BusError, match="port /dev/ttyUSB77 not found: is the adapter plugged"), \
            driver_from_settings(make_settings(), "/dev/ttyUSB77"):
        pass
    settings = make_settings()
    with VirtualBus(settings.sim, settings.bus.baud) as bus, \
            driver_from_settings(settings, bus.port, configure=False), \
            pytest.raises(BusError, match=f"port {bus.port} is busy"), \
            driver_from_settings(settings, bus.port):
        pass
