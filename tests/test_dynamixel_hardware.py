"""The driver's end-to-end checks, written once, run on the virtual bus and, when
``BORESIGHT_PORT`` names a real adapter, on hardware (``-m hardware``).

On hardware the unit is the one in the config (``BORESIGHT_CONFIG``, else the
packaged default) and moves at most 5 degrees from where it stands; everything is
checked through the servos' own registers, never through the simulator.
The release check leaves the servos limp for a moment.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace

import numpy as np
import pytest
from test_dynamixel import make_settings, settle

from boresight import config, dynamixel
from boresight.codes import DriveMode, OperatingMode
from boresight.errors import UnreachableTarget
from boresight.sim import VirtualBus
from boresight.unit import driver_from_settings

STEP_RAD = math.radians(5.0)


@pytest.fixture(params=["sim", pytest.param("hardware", marks=pytest.mark.hardware)])
def unit(request):
    """(settings, port, position tolerance in ticks) for each backend; the virtual
    bus lives for the whole test, so state carries over between drivers."""
    if request.param == "sim":
        settings = make_settings()
        with VirtualBus(settings.sim, settings.bus.baud) as bus:
            yield settings, bus.port, 0
        return
    port = os.environ.get("BORESIGHT_PORT")
    if not port:
        pytest.skip("set BORESIGHT_PORT to a Dynamixel adapter to run on hardware")
    yield config.load(), port, 8  # a loaded servo may stop a few ticks short


def registers(driver: dynamixel.Driver, index: int, *names: str) -> dict[str, int]:
    joint = driver.joints[index]
    return driver.bus.read_items(joint.servo_id, joint.model, names, joint.name)


def test_connect_configures_every_joint(unit):
    settings, port, _ = unit
    with driver_from_settings(settings, port) as driver:
        assert len(driver.firmware) == 2 and driver.torque_on == (True, True)
        for index in range(2):
            values = registers(driver, index, "Operating Mode", "Drive Mode", "Return Delay Time",
                               "Torque Enable", "Profile Velocity")
            assert values["Operating Mode"] == driver.codec.operating_modes[index]
            assert values["Drive Mode"] & (DriveMode.REVERSE | DriveMode.TIME_BASED_PROFILE) == 0
            assert values["Return Delay Time"] == settings.bus.return_delay_us // 2
            assert values["Torque Enable"] == 1
            if driver.codec.operating_modes[index] == OperatingMode.POSITION:
                limits = registers(driver, index, "Min Position Limit", "Max Position Limit")
                assert (limits["Min Position Limit"], limits["Max Position Limit"]) == (
                    driver.min_ticks[index], driver.max_ticks[index])


def test_goals_land_as_ticks_and_limits_hold(unit):
    settings, port, tolerance_ticks = unit
    with driver_from_settings(settings, port) as driver:
        start_rad = driver.read_present().position_rad
        low = np.array([j.min_rad for j in driver.joints])
        high = np.array([j.max_rad for j in driver.joints])
        goal_rad = np.clip(start_rad + STEP_RAD, low, high)
        if np.allclose(goal_rad, start_rad):
            goal_rad = np.clip(start_rad - STEP_RAD, low, high)
        sent = driver.write_goals(goal_rad)
        for index in range(2):
            assert registers(driver, index, "Goal Position")["Goal Position"] == sent[index]
        state = settle(driver)
        assert np.all(np.abs(state.position_ticks - sent) <= tolerance_ticks)
        with pytest.raises(UnreachableTarget):
            driver.write_goals([high[0] + 0.01, goal_rad[1]])
        assert registers(driver, 0, "Goal Position")["Goal Position"] == sent[0]


def test_release_then_hold(unit):
    settings, port, _ = unit
    release = replace(settings, bus=replace(settings.bus, on_exit="release"))
    with driver_from_settings(release, port):
        pass
    with driver_from_settings(settings, port, configure=False) as driver:
        assert [s.torque_on for s in driver.read_status()] == [False, False]
        driver.configure()
        driver.torque(True)
        assert [s.torque_on for s in driver.read_status()] == [True, True]
