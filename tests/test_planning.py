"""Moves under the unit's limits, and the tick samples the loop streams of them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from boresight import config
from boresight.errors import UnreachableTarget
from boresight.planning import (
    MoveOptions,
    checked_tick_samples,
    plan_move_under,
    tick_times_s,
)
from boresight.trajectory import plan_move
from boresight.unit import motion_limits_from_settings, pantilt_from_settings

SETTINGS = config.load()
PANTILT = pantilt_from_settings(SETTINGS)
LIMITS = motion_limits_from_settings(SETTINGS)
GOAL_RAD = np.radians([60.0, 20.0])


def test_options_given_override_the_defaults_one_by_one():
    defaults = MoveOptions("trapezoid", 1.0, 2.0, None)
    assert MoveOptions().over(defaults) == defaults
    assert MoveOptions(speed_rad_s=0.5, duration_s=3.0).over(defaults) == MoveOptions(
        "trapezoid", 0.5, 2.0, 3.0)
    assert MoveOptions("minimum_jerk").over(defaults).profile == "minimum_jerk"


def test_a_move_under_the_limits_is_plan_move_with_the_defaults_filled_in():
    def joint_limited(**options):
        return plan_move(PANTILT, np.zeros(2), GOAL_RAD,
                         joint_speed_rad_s=np.array(LIMITS.joint_speed_rad_s),
                         joint_accel_rad_s2=np.array(LIMITS.joint_accel_rad_s2), **options)

    default = plan_move_under(LIMITS, PANTILT, np.zeros(2), GOAL_RAD)
    expected = joint_limited(profile=SETTINGS.motion.profile,
                             speed_rad_s=SETTINGS.motion.speed_rad_s,
                             accel_rad_s2=SETTINGS.motion.accel_rad_s2)
    t_s = np.linspace(0.0, default.duration_s, 50)
    assert default.duration_s == expected.duration_s
    np.testing.assert_array_equal(default.sample(t_s), expected.sample(t_s))
    slow = plan_move_under(LIMITS, PANTILT, np.zeros(2), GOAL_RAD,
                           MoveOptions(speed_rad_s=math.radians(20.0)))
    assert slow.duration_s > default.duration_s
    fixed = plan_move_under(LIMITS, PANTILT, np.zeros(2), GOAL_RAD,
                            MoveOptions(profile="minimum_jerk", duration_s=2.5))
    assert fixed.duration_s == pytest.approx(2.5) and fixed.profile == "minimum_jerk"
    # A start velocity is where the move starts from.
    moving = plan_move_under(LIMITS, PANTILT, np.zeros(2), GOAL_RAD,
                             start_velocity_rad_s=np.array([0.5, 0.0]))
    np.testing.assert_allclose(moving.velocity(0.0), [0.5, 0.0], atol=1e-9)


@pytest.mark.parametrize(("duration_s", "rate_hz", "ticks"),
                         [(1.0, 100.0, 100), (0.995, 100.0, 100), (0.0, 100.0, 1),
                          (0.03, 100.0, 3), (0.25, 8.0, 2)])
def test_tick_times_are_one_tick_ahead_and_end_exactly_at_the_end(duration_s, rate_hz, ticks):
    times_s = tick_times_s(duration_s, rate_hz)
    assert len(times_s) == ticks
    assert times_s[-1] == duration_s
    np.testing.assert_allclose(times_s[:-1], np.arange(1, ticks) / rate_hz)


def test_checked_tick_samples_are_the_samples_at_the_tick_times_or_refused():
    move = plan_move_under(LIMITS, PANTILT, np.zeros(2), GOAL_RAD)
    samples = checked_tick_samples(move, 100.0, PANTILT)
    np.testing.assert_array_equal(samples, move.sample(tick_times_s(move.duration_s, 100.0)))
    beyond = plan_move_under(LIMITS, PANTILT, np.zeros(2), np.radians([0.0, 89.0]))
    with pytest.raises(UnreachableTarget, match="tilt"):
        checked_tick_samples(beyond, 100.0, PANTILT)
