"""Script files: every step kind, every validation error, the plan, and a run on the virtual bus."""

from __future__ import annotations

import dataclasses
import math
import textwrap

import numpy as np
import pytest

from boresight import config, script
from boresight.controller import Controller
from boresight.errors import ConfigError, UnreachableTarget
from boresight.unit import driver_from_settings, pantilt_from_settings

SETTINGS = config.load()
PANTILT = pantilt_from_settings(SETTINGS)
RATE_HZ = SETTINGS.controller.rate_hz
JOINT_SPEED_RAD_S = np.array([j.max_speed_rad_s for j in SETTINGS.joints])
JOINT_ACCEL_RAD_S2 = np.array([j.max_accel_rad_s2 for j in SETTINGS.joints])


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def parse(tmp_path, text):
    return script.load(write(tmp_path, text))


def make_plan(tmp_path, text, start_rad=(0.0, 0.0)):
    return script.plan(parse(tmp_path, text), SETTINGS, PANTILT, start_rad)


# ---------------------------------------------------------------- parsing each step kind


def test_each_step_kind_parses_with_units_converted(tmp_path):
    steps = parse(tmp_path, """
        description = "all kinds"
        [defaults]
        speed_deg_s = 45
        accel_deg_s2 = 180
        profile = "minimum_jerk"
        [[steps]]
        look_at = [2.0, 0.5, 0.3]
        speed_deg_s = 30
        [[steps]]
        pan_tilt_deg = [30, -10]
        duration_s = 1.5
        profile = "trapezoid"
        [[steps]]
        dwell_s = 0.25
        [[steps]]
        path = "circle"
        center_m = [3, 0, 1]
        radius_m = 0.4
        normal = [1, 0, 0]
        start_deg = 90
        turns = -0.5
        duration_s = 2
        ramp_s = 0.3
        [[steps]]
        path = "line"
        from_m = [0, -1, 0]
        to_m = [0, 1, 0]
        mode = "rail"
        frames = "rotation_minimizing"
        look_in_frame = [0, 0, 1]
        duration_s = 1
        [[steps]]
        repeat = 3
        [[steps.steps]]
        path = "polyline"
        points_m = [[3, 0, 0], [3, 1, 0], [3, 1, 1]]
        closed = true
        smooth = true
        duration_s = 2
    """)
    assert steps.description == "all kinds"
    assert steps.defaults == script.MoveOptions("minimum_jerk", math.radians(45),
                                                math.radians(180), None)
    look, joints, dwell, circle, rail, repeat = steps.steps
    assert look == script.LookAtStep("steps[0]", (2.0, 0.5, 0.3),
                                     script.MoveOptions(speed_rad_s=math.radians(30)))
    assert joints.angles_rad == pytest.approx((math.radians(30), math.radians(-10)))
    assert joints.move == script.MoveOptions(profile="trapezoid", duration_s=1.5)
    assert dwell == script.DwellStep("steps[2]", 0.25)
    assert circle.mode == "look_at" and circle.duration_s == 2.0 and circle.ramp_s == 0.3
    assert circle.curve.radius_m == 0.4 and circle.curve.turns == -0.5
    assert circle.curve.start_rad == pytest.approx(math.pi / 2)
    assert rail.mode == "rail" and rail.frames == "rotation_minimizing"
    assert rail.look_in_frame == (0.0, 0.0, 1.0)
    assert rail.curve.points_m.tolist() == [[0, -1, 0], [0, 1, 0]]
    assert rail.ramp_s == script.DEFAULT_RAMP_S
    assert repeat.count == 3 and repeat.steps[0].where == "steps[5].steps[0]"
    assert repeat.steps[0].curve.closed and repeat.steps[0].curve.smooth


def test_polyline_from_csv_relative_to_the_script(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "w.csv").write_text("x_m,y_m,z_m\n3,0,0\n3,1,0\n")
    steps = script.load(write(tmp_path / "sub", """
        [[steps]]
        path = "polyline"
        csv = "w.csv"
        duration_s = 1
    """))
    assert steps.steps[0].curve.points_m.tolist() == [[3, 0, 0], [3, 1, 0]]


# ---------------------------------------------------------------- each validation error

ERRORS = [
    ("", "steps: must be a non-empty array of tables"),
    ("steps = []", "steps: must be a non-empty array of tables"),
    ("steps = [1, 2]", "steps: must be a non-empty array of tables"),
    ("foo = 1\n[[steps]]\ndwell_s = 1", "foo: unknown key (value 1)"),
    ("description = 3\n[[steps]]\ndwell_s = 1", "description: must be a string, got 3"),
    ("[defaults]\nduration_s = 1\n[[steps]]\ndwell_s = 1", "defaults.duration_s: unknown key"),
    ("[defaults]\nspeed_deg_s = -1\n[[steps]]\ndwell_s = 1",
     "defaults.speed_deg_s: must be finite"),
    ("[[steps]]\nspeed_deg_s = 3",
     "steps[0]: needs exactly one of look_at, pan_tilt_deg, dwell_s, path, repeat; "
     "got none (keys: speed_deg_s)"),
    ("[[steps]]\nlook_at = [1, 2, 3]\ndwell_s = 1", "steps[0]: needs exactly one of"),
    ("[[steps]]\nlook_at = [1, 2]", "steps[0].look_at: must be 3 finite numbers, got [1, 2]"),
    ("[[steps]]\nlook_at = ['a', 1, 2]", "steps[0].look_at: must be 3 finite numbers"),
    ("[[steps]]\nlook_at = [nan, 1, 2]", "steps[0].look_at: must be 3 finite numbers"),
    ("[[steps]]\npan_tilt_deg = [1, 2, 3]", "steps[0].pan_tilt_deg: must be 2 finite numbers"),
    ("[[steps]]\ndwell_s = -1", "steps[0].dwell_s: must be finite, >= 0"),
    ("[[steps]]\ndwell_s = 'long'", "steps[0].dwell_s: must be a number, got 'long'"),
    ("[[steps]]\nlook_at = [1, 2, 3]\nspeed_deg_s = 0",
     "steps[0].speed_deg_s: must be finite, > 0"),
    ("[[steps]]\nlook_at = [1, 2, 3]\naccel_deg_s2 = inf", "steps[0].accel_deg_s2: must be finite"),
    ("[[steps]]\nlook_at = [1, 2, 3]\nduration_s = 0", "steps[0].duration_s: must be finite, > 0"),
    ("[[steps]]\nlook_at = [1, 2, 3]\nspeed_deg_s = 10\nduration_s = 1",
     "steps[0].duration_s: give speed_deg_s or duration_s, not both"),
    ("[[steps]]\nlook_at = [1, 2, 3]\nprofile = 'bang'",
     "steps[0].profile: must be one of trapezoid, minimum_jerk, got 'bang'"),
    ("[[steps]]\nlook_at = [1, 2, 3]\nspede_deg_s = 3",
     "steps[0].spede_deg_s: unknown key (value 3)"),
    ("[[steps]]\ndwell_s = 1\nprofile = 'trapezoid'", "steps[0].profile: unknown key"),
    ("[[steps]]\nrepeat = 0\n[[steps.steps]]\ndwell_s = 1",
     "steps[0].repeat: must be in [1, 10000]"),
    ("[[steps]]\nrepeat = 2", "steps[0].steps: must be a non-empty array of tables"),
    ("[[steps]]\ndwell_s = 1\n[[steps]]\nrepeat = 2\n[[steps.steps]]\ndwell_s = 1\n"
     "[[steps.steps]]\nlook_at = [1]", "steps[1].steps[1].look_at: must be 3 finite numbers"),
    ("[[steps]]\npath = 'spiral'\nduration_s = 1",
     "steps[0].path: must be one of circle, line, polyline, got 'spiral'"),
    ("[[steps]]\npath = 'circle'\ncenter_m = [3, 0, 0]\nradius_m = 1",
     "steps[0].duration_s: missing value"),
    ("[[steps]]\npath = 'circle'\ncenter_m = [3, 0, 0]\nradius_m = 0\nduration_s = 1",
     "steps[0].radius_m: must be finite, > 0"),
    ("[[steps]]\npath = 'circle'\nradius_m = 1\nduration_s = 1",
     "steps[0].center_m: must be 3 finite numbers, got None"),
    ("[[steps]]\npath = 'circle'\ncenter_m = [3, 0, 0]\nradius_m = 1\nnormal = [0, 0, 0]\n"
     "duration_s = 1", "steps[0].normal: must not be zero"),
    ("[[steps]]\npath = 'circle'\ncenter_m = [3, 0, 0]\nradius_m = 1\nturns = 0\nduration_s = 1",
     "steps[0].turns: must not be 0"),
    ("[[steps]]\npath = 'circle'\ncenter_m = [3, 0, 0]\nradius_m = 1\nduration_s = 1\n"
     "from_m = [1, 1, 1]", "steps[0].from_m: unknown key"),
    ("[[steps]]\npath = 'line'\nfrom_m = [1, 1, 1]\nto_m = [1, 1, 1]\nduration_s = 1",
     "steps[0].to_m: must differ from from_m, got [1.0, 1.0, 1.0]"),
    ("[[steps]]\npath = 'polyline'\npoints_m = [[3, 0, 0], [3, 1, 0]]\ncsv = 'a.csv'\n"
     "duration_s = 1", "steps[0]: a polyline needs points_m (inline) or csv (a file)"),
    ("[[steps]]\npath = 'polyline'\nduration_s = 1", "steps[0]: a polyline needs points_m"),
    ("[[steps]]\npath = 'polyline'\npoints_m = [[3, 0, 0]]\nduration_s = 1",
     "steps[0].points_m: must be a list of at least 2 points"),
    ("[[steps]]\npath = 'polyline'\npoints_m = [[3, 0, 0], [3, 1]]\nduration_s = 1",
     "steps[0].points_m[1]: must be 3 finite numbers, got [3, 1]"),
    ("[[steps]]\npath = 'polyline'\npoints_m = [[3, 0, 0], [3, 0, 0]]\nduration_s = 1",
     "steps[0].points_m: the polyline has zero length"),
    ("[[steps]]\npath = 'polyline'\ncsv = 'missing.csv'\nduration_s = 1",
     "missing.csv: points file not found"),
    ("[[steps]]\npath = 'polyline'\ncsv = ''\nduration_s = 1",
     "steps[0].csv: must be a non-empty string"),
    ("[[steps]]\npath = 'polyline'\npoints_m = [[3, 0, 0], [3, 1, 0]]\nclosed = 'yes'\n"
     "duration_s = 1", "steps[0].closed: must be true or false, got 'yes'"),
    ("[[steps]]\npath = 'line'\nfrom_m = [0, 0, 0]\nto_m = [0, 1, 0]\nmode = 'fly'\n"
     "duration_s = 1", "steps[0].mode: must be one of look_at, rail, got 'fly'"),
    ("[[steps]]\npath = 'line'\nfrom_m = [0, 0, 0]\nto_m = [0, 1, 0]\nframes = 'frenet'\n"
     "duration_s = 1", 'steps[0].frames: only for mode = "rail"'),
    ("[[steps]]\npath = 'line'\nfrom_m = [0, 0, 0]\nto_m = [0, 1, 0]\nmode = 'rail'\n"
     "frames = 'bishop'\nduration_s = 1",
     "steps[0].frames: must be one of frenet, rotation_minimizing"),
    ("[[steps]]\npath = 'line'\nfrom_m = [0, 0, 0]\nto_m = [0, 1, 0]\nmode = 'rail'\n"
     "look_in_frame = [0, 0, 0]\nduration_s = 1", "steps[0].look_in_frame: must not be zero"),
    ("[[steps]]\npath = 'line'\nfrom_m = [0, 0, 0]\nto_m = [0, 1, 0]\nramp_s = -1\n"
     "duration_s = 1", "steps[0].ramp_s: must be finite, >= 0"),
    ("[[steps]]\npath = 'line'\nfrom_m = [0, 0, 0]\nto_m = [0, 1, 0]\nduration_s = 1\n"
     "speed_deg_s = 10\n[[steps]]\nlook_at = [1, 2]", "steps[1].look_at: must be 3 finite"),
]


@pytest.mark.parametrize(("text", "message"), ERRORS, ids=[e[1][:40] for e in ERRORS])
def test_each_validation_error_names_file_step_and_key(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        script.load(path)
    assert message in str(info.value)
    assert str(info.value).startswith(f"{path}: ")
    assert "\n" not in str(info.value)


def test_the_documented_example_message(tmp_path):
    steps = "".join("[[steps]]\ndwell_s = 0.1\n" for _ in range(6))
    path = tmp_path / "survey.toml"
    path.write_text(steps + "[[steps]]\nlook_at = [1, 2]\n")
    with pytest.raises(ConfigError) as info:
        script.load(path)
    assert str(info.value) == f"{path}: steps[6].look_at: must be 3 finite numbers, got [1, 2]"


def test_bad_toml_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="invalid TOML"):
        script.load(write(tmp_path, "[[steps]\n"))
    with pytest.raises(ConfigError, match="script file not found"):
        script.load(tmp_path / "nope.toml")


# ---------------------------------------------------------------- planning


def joint_rates_within_limits(angles_rad):
    at_rest = np.concatenate([angles_rad[:1], angles_rad, angles_rad[-1:]])
    speed = np.abs(np.diff(at_rest, axis=0)).max(axis=0) * RATE_HZ
    accel = np.abs(np.diff(at_rest, 2, axis=0)).max(axis=0) * RATE_HZ**2
    return np.all(speed <= JOINT_SPEED_RAD_S * (1 + 1e-6)) and np.all(
        accel <= JOINT_ACCEL_RAD_S2 * (1 + 1e-6))


def test_look_at_solves_near_the_previous_goal_and_moves_there(tmp_path):
    plan = make_plan(tmp_path, """
        [[steps]]
        look_at = [2.0, 0.5, 0.3]
        [[steps]]
        look_at = [-1.0, 2.0, 0.5]
    """, start_rad=(0.1, 0.0))
    first, second = plan.segments
    assert first.kind == "look_at" and first.settle and first.step == 1
    goal = PANTILT.solve([2.0, 0.5, 0.3], near=(0.1, 0.0))
    assert np.allclose(first.motion.goal_rad, goal)
    assert np.allclose(first.motion.sample(0.0), (0.1, 0.0))
    assert PANTILT.pointing_error(first.motion.sample(first.motion.duration_s),
                                  first.targets_m) < 1e-9
    assert np.allclose(second.motion.goal_rad,
                       PANTILT.solve([-1.0, 2.0, 0.5], near=first.motion.goal_rad))
    assert np.allclose(second.motion.sample(0.0), first.motion.goal_rad)
    assert second.start_s == pytest.approx(first.motion.duration_s)
    assert plan.duration_s == pytest.approx(first.motion.duration_s + second.motion.duration_s)


def test_move_options_step_over_defaults_over_config(tmp_path):
    def duration(text):
        return make_plan(tmp_path, text).segments[0].motion.duration_s

    base = duration("[[steps]]\npan_tilt_deg = [60, 0]")
    slow_default = duration("[defaults]\nspeed_deg_s = 20\n[[steps]]\npan_tilt_deg = [60, 0]")
    slower_step = duration("[defaults]\nspeed_deg_s = 20\n[[steps]]\npan_tilt_deg = [60, 0]\n"
                           "speed_deg_s = 10")
    assert base < slow_default < slower_step
    assert slower_step == pytest.approx(6.0, rel=0.1)  # 60 deg at 10 deg/s, plus ramps
    fixed = make_plan(tmp_path, "[[steps]]\npan_tilt_deg = [60, 0]\nduration_s = 2.5\n"
                                "profile = 'minimum_jerk'").segments[0].motion
    assert fixed.duration_s == pytest.approx(2.5)
    assert fixed.profile == "minimum_jerk"
    assert np.allclose(fixed.goal_rad, np.radians([60, 0]))


def test_dwell_holds_the_previous_goal(tmp_path):
    plan = make_plan(tmp_path, "[[steps]]\npan_tilt_deg = [10, 5]\n[[steps]]\ndwell_s = 0.75")
    dwell = plan.segments[1]
    assert dwell.kind == "dwell" and not dwell.settle
    assert dwell.motion.duration_s == 0.75
    assert np.allclose(dwell.motion.sample(np.array([0.0, 0.5])), np.radians([[10, 5]] * 2))
    assert np.all(dwell.motion.velocity(0.3) == 0.0)


def test_dwell_first_holds_the_start(tmp_path):
    plan = make_plan(tmp_path, "[[steps]]\ndwell_s = 0.5", start_rad=(0.2, -0.1))
    assert np.allclose(plan.segments[0].motion.goal_rad, (0.2, -0.1))


def test_circle_path_is_sampled_at_the_tick_on_target_and_within_the_limits(tmp_path):
    plan = make_plan(tmp_path, """
        [[steps]]
        path = "circle"
        center_m = [3.0, 0.0, 0.8]
        radius_m = 0.6
        normal = [-1, 0, 0]
        duration_s = 3.0
    """)
    approach, track = plan.segments
    assert approach.kind == "approach" and approach.settle
    assert track.kind == "path" and not track.settle
    angles = track.motion.angles_rad
    assert angles.shape == (round(3.0 * RATE_HZ) + 1, 2)
    assert track.motion.duration_s == pytest.approx(3.0)
    assert np.allclose(np.linalg.norm(track.targets_m - [3.0, 0.0, 0.8], axis=1), 0.6)
    assert np.allclose(track.targets_m[0], [3.0, 0.0, 1.4])
    assert np.all(PANTILT.pointing_error(angles, track.targets_m) < 1e-9)
    assert joint_rates_within_limits(angles)
    assert np.allclose(approach.motion.goal_rad, angles[0])
    assert np.allclose(track.motion.sample(track.motion.times_s), angles)
    assert np.allclose(track.motion.goal_rad, angles[-1])
    # Linear between samples, the velocity of the segment containing t.
    assert np.allclose(track.motion.sample(0.5 / RATE_HZ), angles[:2].mean(axis=0))
    assert np.allclose(track.motion.velocity(0.5 / RATE_HZ), (angles[1] - angles[0]) * RATE_HZ)


def test_rail_path_looks_along_the_path_frame(tmp_path):
    plan = make_plan(tmp_path, """
        [[steps]]
        path = "circle"
        center_m = [2.0, 0.0, 0.0]
        radius_m = 2.0
        start_deg = 135
        turns = 0.25
        mode = "rail"
        frames = "rotation_minimizing"
        look_in_frame = [0, 0, -1]
        duration_s = 2.0
    """)
    track = plan.segments[1]
    boresight = PANTILT.forward(track.motion.angles_rad[:, 0], track.motion.angles_rad[:, 1])
    assert np.allclose(boresight[:, :3, 0], track.directions, atol=1e-9)
    # Looking toward the circle's centre: pan from -45 to +45 degrees.
    assert np.degrees(track.motion.angles_rad[[0, -1], 0]) == pytest.approx([-45, 45], abs=0.5)
    assert joint_rates_within_limits(track.motion.angles_rad)


def test_rail_picks_the_branch_inside_the_limits(tmp_path):
    # Along -y looking "right" of travel is -x, a pan of 180 degrees: beyond +-170.
    with pytest.raises(UnreachableTarget, match=r"steps\[0\].path \(sample 0 of 101"):
        make_plan(tmp_path, """
            [[steps]]
            path = "line"
            from_m = [0, 1, 0]
            to_m = [0, -1, 0]
            mode = "rail"
            look_in_frame = [0, 0, 1]
            duration_s = 1
        """)
    # Looking back and up is reachable over the top (tilt > 90) when the tilt
    # limit allows it, though pan = 180 (the branch without the flip) is not.
    over_the_top = dataclasses.replace(PANTILT, tilt_limits=(-1.0, math.radians(175)))
    steps = parse(tmp_path, """
        [[steps]]
        path = "line"
        from_m = [0, 0, 0]
        to_m = [-1, 0, 0.2]
        mode = "rail"
        duration_s = 1
    """)
    for start_deg in ((0.0, 0.0), (160.0, 0.0), (-160.0, 0.0)):
        plan = script.plan(steps, SETTINGS, over_the_top, np.radians(start_deg))
        angles_deg = np.degrees(plan.segments[1].motion.angles_rad)
        assert angles_deg == pytest.approx(np.tile([0.0, 180 - 11.31], (101, 1)), abs=0.01)


def test_repeat_blocks_expand_with_passes_numbered(tmp_path):
    plan = make_plan(tmp_path, """
        [[steps]]
        dwell_s = 0.1
        [[steps]]
        repeat = 2
        [[steps.steps]]
        pan_tilt_deg = [20, 0]
        [[steps.steps]]
        repeat = 2
        [[steps.steps.steps]]
        pan_tilt_deg = [-20, 0]
        [[steps]]
        dwell_s = 0.1
    """)
    assert plan.steps == 8
    assert [s.where for s in plan.segments] == [
        "steps[0]",
        "steps[1].steps[0] (pass 1/2)",
        "steps[1].steps[1].steps[0] (pass 1/2, pass 1/2)",
        "steps[1].steps[1].steps[0] (pass 1/2, pass 2/2)",
        "steps[1].steps[0] (pass 2/2)",
        "steps[1].steps[1].steps[0] (pass 2/2, pass 1/2)",
        "steps[1].steps[1].steps[0] (pass 2/2, pass 2/2)",
        "steps[2]"]
    assert [s.step for s in plan.segments] == list(range(1, 9))
    assert np.degrees([s.motion.goal_rad[0] for s in plan.segments]) == pytest.approx(
        [0, 20, -20, -20, 20, -20, -20, -20])
    # Moving to where the unit already is takes no time.
    assert plan.segments[3].motion.duration_s == 0.0
    ends = [s.end_s for s in plan.segments]
    assert [s.start_s for s in plan.segments[1:]] == pytest.approx(ends[:-1])


LATE_FAILURE = """
[[steps]]
look_at = [2.0, 0.5, 0.3]
[[steps]]
dwell_s = 0.2
[[steps]]
pan_tilt_deg = [30, 10]
[[steps]]
repeat = 2
[[steps.steps]]
look_at = [3.0, -1.0, 0.5]
[[steps]]
path = "circle"
center_m = [3.0, 0.0, 0.8]
radius_m = 0.5
duration_s = 3
normal = [1, 0, 0]
[[steps]]
look_at = [0.0, 0.2, 5.0]   # nearly straight up: tilt beyond its 85 degree limit
"""


def test_a_late_unreachable_step_fails_the_whole_plan(tmp_path):
    with pytest.raises(UnreachableTarget) as info:
        make_plan(tmp_path, LATE_FAILURE)
    message = str(info.value)
    assert message.startswith(f"{tmp_path / 's.toml'}: steps[5].look_at: target [0, 0.2, 5] m")
    assert "tilt would need 87.458 deg, 2.458 deg beyond its limit 85.000 deg" in message
    assert info.value.joint == "tilt"


@pytest.mark.parametrize(("text", "message"), [
    ("[[steps]]\npan_tilt_deg = [175, 0]",
     r"steps\[0\].pan_tilt_deg: pan 175.000 deg is 5.000 deg beyond its limit 170.000 deg"),
    ("[[steps]]\nlook_at = [-3.0, 0.1, 0.0]",
     r"steps\[0\].look_at: target \[-3, 0.1, 0\] m is out of reach: pan would need 178.091"),
    ("[[steps]]\npath = 'line'\nfrom_m = [3, 0, 4]\nto_m = [-3, 0, 4]\nduration_s = 5",
     r"steps\[0\].path \(sample \d+ of 501 at t = [\d.]+ s, target \[[-\d., ]+\]\): "),
    ("[[steps]]\npath = 'circle'\ncenter_m = [2, 0, 0]\nradius_m = 1.5\nduration_s = 0.5",
     r"steps\[0\].duration_s: tracking the path in 0.5 s needs pan at [\d.]+ deg/s\^?2?, over "
     r"its limit [\d.]+ deg/s\^?2?; try duration_s >= [\d.]+"),
])
def test_planning_errors_name_the_step_and_key(tmp_path, text, message):
    with pytest.raises(UnreachableTarget, match=message):
        make_plan(tmp_path, text)


@pytest.mark.parametrize(("turns", "duration_s", "ramp_s"), [(1, 0.01, 0.5), (3, 0.03, 0.0)])
def test_a_path_too_short_for_the_tick_to_follow_its_curve_is_refused(tmp_path, turns,
                                                                     duration_s, ramp_s):
    # Whole turns in as many ticks: every sample is the same point, so the joint
    # rates the samples show are zero, yet the curve would be skipped.
    text = (f"[[steps]]\npath = 'circle'\ncenter_m = [2, 0, 0]\nradius_m = 0.5\n"
            f"normal = [-1, 0, 0]\nturns = {turns}\nduration_s = {duration_s}\n"
            f"ramp_s = {ramp_s}")
    length_m = 2.0 * math.pi * 0.5 * turns
    with pytest.raises(ConfigError, match=rf"s.toml: steps\[0\].duration_s: {turns + 1} samples "
                                          rf"at 100 Hz in {duration_s:g} s span 0.000 m of the "
                                          rf"{length_m:.3f} m curve: too few to follow it"):
        make_plan(tmp_path, text)


def test_the_suggested_duration_for_a_fast_path_plans(tmp_path):
    text = "[[steps]]\npath = 'circle'\ncenter_m = [2, 0, 0]\nradius_m = 1.5\nduration_s = {}"
    with pytest.raises(UnreachableTarget) as info:
        make_plan(tmp_path, text.format(0.5))
    suggested = float(str(info.value).split("try duration_s >= ")[1].split()[0])
    assert make_plan(tmp_path, text.format(suggested)).duration_s > suggested


def test_plan_describe_and_dict(tmp_path):
    plan = make_plan(tmp_path, "[[steps]]\nlook_at = [2.0, 0.5, 0.3]\n[[steps]]\ndwell_s = 1")
    text = plan.describe()
    assert "2 steps" in text and "look at (2, 0.5, 0.3) m" in text and "dwell" in text
    data = plan.to_dict()
    assert data["steps"] == 2 and len(data["segments"]) == 2
    assert data["segments"][1]["kind"] == "dwell"
    assert data["duration_s"] == pytest.approx(plan.duration_s)
    assert data["segments"][0]["goal_pan_deg"] == pytest.approx(
        math.degrees(PANTILT.solve([2.0, 0.5, 0.3])[0]))


# ---------------------------------------------------------------- running on the virtual bus


def instant_settings():
    return dataclasses.replace(SETTINGS, sim=dataclasses.replace(SETTINGS.sim, timing="instant"))


def contains_in_order(log, samples, max_skipped):
    """Whether a contiguous stretch of ``log`` is ``samples`` in order, from the first to
    the last, with at most ``max_skipped`` samples missing in a row."""
    for start in range(len(log)):
        position = -1
        for entry in log[start:]:
            window = range(position + 1, min(position + 2 + max_skipped, len(samples)))
            later = [j for j in window if samples[j] == entry]
            if not later or (position < 0 and later[0] != 0):
                break
            position = later[0]
            if position == len(samples) - 1:
                return True
    return False


def test_execute_runs_every_kind_and_the_bus_gets_the_planned_goals(tmp_path):
    settings = instant_settings()
    steps = parse(tmp_path, """
        [[steps]]
        look_at = [2.0, 0.5, 0.3]
        speed_deg_s = 180
        [[steps]]
        dwell_s = 0.1
        [[steps]]
        path = "circle"
        center_m = [3.0, 0.0, 0.5]
        radius_m = 0.3
        normal = [1, 0, 0]
        duration_s = 0.8
        ramp_s = 0.2
        [[steps]]
        path = "line"
        from_m = [0, -0.2, 0]
        to_m = [0, 0.2, 0]
        mode = "rail"
        look_in_frame = [0, 0, 1]
        duration_s = 0.4
        ramp_s = 0.1
    """)
    with driver_from_settings(settings, port="sim") as driver:
        controller = Controller(settings, driver, PANTILT)
        plan = script.plan(steps, settings, PANTILT, start_rad=controller.commanded_rad)
        result = script.execute(plan, controller)
        goals = np.stack([driver.link.sim.goal_log(j.servo_id) for j in settings.joints], axis=-1)
        path_ticks = driver.goal_ticks(plan.segments[3].motion.angles_rad)
        final_ticks = driver.goal_ticks(plan.segments[-1].motion.goal_rad)
        goal_rad = driver.ticks_to_rad(goals)
    PANTILT.check_limits(goal_rad)
    assert tuple(goals[-1]) == tuple(final_ticks)
    # The circle's samples reached the bus in order (a skipped tick skips a sample).
    assert contains_in_order(goals.tolist(), path_ticks.tolist(), result.stats.skipped_ticks)
    assert result.settled
    one_tick_rad = settings.pan.model.rad_per_tick
    assert result.max_pointing_error_rad <= 2 * one_tick_rad
    assert result.max_tracking_error_rad > 0
    if result.stats.skipped_ticks == 0:  # a stalled loop leaves the unit behind the plan
        assert result.max_tracking_error_rad < math.radians(1.0)
    ran = result.stats.ticks + result.stats.skipped_ticks
    assert ran >= round(plan.duration_s * RATE_HZ) - len(plan.segments)
    data = result.to_dict()
    for key in ("steps", "duration_s", "max_pointing_error_deg", "ticks", "overruns"):
        assert key in data
    assert data["steps"] == 4
    assert "4 steps in" in result.text()


def test_a_path_past_half_a_turn_keeps_turning_instead_of_wrapping(tmp_path):
    # Pan may turn +-340 degrees: a circle around the unit is followed through
    # 180 degrees (solved near the previous sample), not wrapped back to -180.
    wide = dataclasses.replace(PANTILT, pan_limits=(-math.radians(340), math.radians(340)))
    plan = script.plan(parse(tmp_path, """
        [[steps]]
        path = "circle"
        center_m = [0.0, 0.0, 0.5]
        radius_m = 3.0
        turns = 0.8
        duration_s = 20
    """), SETTINGS, wide)
    track = plan.segments[1]
    angles = track.motion.angles_rad
    assert np.max(np.abs(np.diff(angles, axis=0))) < 0.01
    assert np.degrees(angles[-1, 0]) == pytest.approx(288.0, abs=0.5)
    assert np.all(wide.pointing_error(angles, track.targets_m) < 1e-9)
