"""The fixed-tick controller: the scheduler with an injected clock, then end to end
on the virtual bus through a real pty."""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from boresight import config
from boresight import controller as controller_module
from boresight.controller import Controller, Ticker
from boresight.errors import BusError, ServoError, UnreachableTarget
from boresight.kinematics import PanTilt
from boresight.sim import VirtualBus
from boresight.telemetry import TickLog, read_tick_log
from boresight.unit import driver_from_settings, pantilt_from_settings

PACKAGED = Path(config.__file__).parent / "data" / "pantilt.toml"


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


def _run(ticker: Ticker, clock: FakeClock, work_s, ticks: int) -> list[float]:
    """Run ``ticks`` ticks with ``work_s(index)`` of work each; return tick start times."""
    starts = []
    ticker.start()
    for _ in range(ticks):
        starts.append(clock.now)
        clock.work(work_s(ticker.index))
        ticker.wait()
    return starts


def test_deadlines_are_absolute_so_varying_work_never_drifts():
    clock = FakeClock()
    ticker = Ticker(100.0, clock=clock, sleep=clock.sleep, spin_s=0.0)
    rng = np.random.default_rng(5)
    work = rng.uniform(0.0, 0.009, size=2000)
    starts = np.array(_run(ticker, clock, lambda k: work[k], 2000))
    lateness = starts - (ticker.t0 + np.arange(2000) / 100.0)
    assert np.abs(lateness).max() < 5e-6
    assert ticker.overruns == 0 and ticker.skipped == 0
    assert ticker.ticks == 2001


def test_a_late_tick_skips_to_the_next_deadline_instead_of_bursting():
    clock = FakeClock()
    ticker = Ticker(100.0, clock=clock, sleep=clock.sleep, spin_s=0.0)
    # tick 3 works 25 ms: deadlines 4 and 5 pass while it runs.
    starts = np.array(_run(ticker, clock, lambda k: 0.025 if k == 3 else 0.002, 6))
    indices = np.rint((starts - ticker.t0) * 100.0).astype(int)
    assert list(indices) == [0, 1, 2, 3, 6, 7]
    assert np.diff(starts).min() > 0.0099
    assert ticker.overruns == 1 and ticker.skipped == 2


def test_precise_sleep_spins_through_the_sleep_overshoot():
    # time.sleep wakes 0.3 ms late; sleeping until 0.5 ms before the deadline and
    # spinning the rest starts every tick on time.
    clock = FakeClock(overshoot_s=0.0003)
    ticker = Ticker(500.0, clock=clock, sleep=clock.sleep, spin_s=0.0005)
    _run(ticker, clock, lambda k: 0.0005, 200)
    assert np.allclose(clock.sleeps, 0.002 - 0.0005 - 0.0005, atol=1e-6)
    jitter = np.frombuffer(ticker.jitter_s, dtype=float)
    assert jitter.max() < 2e-6
    # Without the spin the overshoot is the jitter.
    clock = FakeClock(overshoot_s=0.0003)
    ticker = Ticker(500.0, clock=clock, sleep=clock.sleep, spin_s=0.0)
    _run(ticker, clock, lambda k: 0.0005, 200)
    jitter = np.frombuffer(ticker.jitter_s, dtype=float)
    assert np.allclose(jitter, 0.0003, atol=2e-6)


def test_since_a_mark_counts_only_later_ticks():
    clock = FakeClock()
    ticker = Ticker(50.0, clock=clock, sleep=clock.sleep, spin_s=0.0)
    _run(ticker, clock, lambda k: 0.05 if k == 1 else 0.0, 5)
    mark = ticker.mark()
    _run(ticker, clock, lambda k: 0.0, 3)
    ticks, overruns, skipped, jitter, _ = ticker.since(mark)
    assert (ticks, overruns, skipped, jitter.size) == (4, 0, 0, 3)
    assert ticker.overruns == 1


def _span(ticker: Ticker, clock: FakeClock, ticks: int, work_s: float = 0.001) -> list[float]:
    """One span of ``ticks`` ticks as the controller runs it (start, wait, stop)."""
    starts = []
    ticker.start()
    for k in range(ticks):
        starts.append(clock.now)
        clock.work(work_s)
        if k < ticks - 1:
            ticker.wait()
    ticker.stop()
    return starts


def test_a_span_after_stop_keeps_the_schedule_and_counts_its_last_tick():
    clock = FakeClock()
    ticker = Ticker(100.0, clock=clock, sleep=clock.sleep, spin_s=0.0,
                    cpu_clock=lambda: clock.now)
    first = _span(ticker, clock, 3)
    clock.work(0.004)  # between spans: less than a tick
    second = _span(ticker, clock, 2)
    starts = np.array(first + second)
    np.testing.assert_allclose(starts - first[0], np.arange(5) / 100.0, atol=1e-5)
    assert ticker.ticks == 5 and ticker.overruns == 0
    # Every tick's work is counted, the last of each span too.
    assert ticker.cpu_s == pytest.approx(5 * 0.001, abs=1e-5)
    # Work between spans longer than a tick: the next span starts at once (no burst
    # of catch-up ticks, no overrun counted).
    clock.work(0.05)
    before = clock.now
    third = _span(ticker, clock, 1)
    assert third[0] == pytest.approx(before, abs=1e-6) and ticker.overruns == 0


@pytest.mark.parametrize("rate_hz", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_rate_is_refused(rate_hz):
    with pytest.raises(ValueError, match="tick rate"):
        Ticker(rate_hz)


# --- end to end on the virtual bus ------------------------------------------------------

TARGET = np.array([2.0, 0.5, 0.3])


def _settings(**sections):
    """The packaged unit with ``instant`` bus timing and section overrides
    (``controller={"rate_hz": 200.0}``)."""
    data = config.tomllib.loads(PACKAGED.read_text())
    data["sim"]["timing"] = "instant"
    for section, values in sections.items():
        data.setdefault(section, {}).update(values)
    return config.from_dict(data, "test")


def _rad_per_tick(settings) -> float:
    return settings.pan.model.rad_per_tick


class Ticks:
    """An on_tick hook that keeps every record (and can interrupt at a tick)."""

    def __init__(self, interrupt_at: int | None = None):
        self.records = []
        self.interrupt_at = interrupt_at

    def __call__(self, record):
        self.records.append(record)
        if len(self.records) == self.interrupt_at:
            raise KeyboardInterrupt

    @property
    def sent(self) -> np.ndarray:
        return np.array([r.goal_ticks for r in self.records if r.wrote]).reshape(-1, 2)


def test_aim_settles_within_a_tick_angle_and_the_bus_got_exactly_the_plan():
    settings = _settings()
    pantilt = pantilt_from_settings(settings)
    ticks = Ticks()
    with driver_from_settings(settings, port="sim") as driver:
        driver.link.sim.clear_logs()
        controller = Controller(settings, driver, pantilt, on_tick=ticks)
        goal_rad = pantilt.solve(TARGET, near=controller.commanded_rad)
        move = controller.plan(goal_rad)
        result = controller.aim(goal_rad, target=TARGET)
        goals = np.array([driver.link.sim.goal_log(j.servo_id) for j in settings.joints]).T
        limits = driver.min_ticks, driver.max_ticks
    assert result.settled
    assert result.pointing_error_rad <= _rad_per_tick(settings)
    assert float(pantilt.pointing_error(result.present_rad, TARGET)) == result.pointing_error_rad
    np.testing.assert_array_equal(result.goal_rad, goal_rad)
    assert np.all(np.abs(result.present_ticks - result.goal_ticks)
                  <= settings.controller.settle_tolerance_ticks)
    # The servos received every goal the controller sent, in order, all in limits...
    np.testing.assert_array_equal(goals, ticks.sent)
    assert np.all((goals >= limits[0]) & (goals <= limits[1]))
    # ...and those are the planned samples at the ticks that ran (one tick ahead).
    written = [r for r in ticks.records if r.wrote]
    times_s = controller.tick_times_s(move)
    index = np.minimum(np.rint(np.array([r.t_s for r in written]) * 100.0).astype(int),
                       len(times_s) - 1)
    np.testing.assert_array_equal(np.array([r.cmd_rad for r in written]),
                                  move.sample(times_s[index]))
    np.testing.assert_array_equal(goals, driver.goal_ticks(move.sample(times_s[index])))
    assert goals[-1].tolist() == result.goal_ticks.tolist()
    stats = result.stats
    assert stats.writes == len(written) and stats.ticks == len(ticks.records)
    assert stats.ticks == stats.writes + (stats.ticks - stats.writes)
    assert stats.reads >= stats.ticks and stats.retries == 0
    assert 0.0 <= stats.jitter_p50_s <= stats.jitter_p99_s <= stats.jitter_max_s


def test_a_joint_angle_aim_and_home_and_the_log_rows(tmp_path):
    settings = _settings(bus={"read_every_ticks": 3})
    pantilt = pantilt_from_settings(settings)
    path = tmp_path / "ticks.csv"
    goal_rad = np.radians([30.0, -20.0])
    with TickLog(path) as log, driver_from_settings(settings, port="sim") as driver:
        controller = Controller(settings, driver, pantilt, log=log)
        result = controller.aim(goal_rad, profile="minimum_jerk", duration_s=0.3)
        home = controller.aim(np.zeros(2))
    assert result.settled and home.settled
    assert result.target is None and result.targets == 0
    assert result.pointing_error_rad <= _rad_per_tick(settings)
    np.testing.assert_array_equal(home.present_ticks, [2048, 2048])
    table = read_tick_log(path)
    rows = len(table["t_s"])
    assert rows == controller.stats.ticks == result.stats.ticks + home.stats.ticks
    assert np.all(np.diff(table["t_s"]) > 0)
    # While following, a read every third tick; while settling, every tick.
    follow_rows = result.stats.writes
    read = ~np.isnan(table["pan_present_rad"][:follow_rows])
    assert 0 < read.sum() < follow_rows
    read = ~np.isnan(table["pan_present_rad"])
    present_ticks = np.stack([table["pan_present_ticks"], table["tilt_present_ticks"]], -1)
    np.testing.assert_array_equal(table["pan_present_rad"][read],
                                  driver.ticks_to_rad(present_ticks[read])[:, 0])
    np.testing.assert_allclose(table["pan_cmd_rad"][result.stats.ticks - 1], goal_rad[0])


def test_one_tick_schedule_through_move_settle_dwell_and_the_next_move():
    # The controller's clock is a fake one that moves only when slept on, so the
    # deadlines are exact whatever the machine's load.
    settings = _settings()
    pantilt = pantilt_from_settings(settings)
    clock = FakeClock()
    ticks = Ticks()
    with driver_from_settings(settings, port="sim") as driver:
        controller = Controller(settings, driver, pantilt, clock=clock, sleep=clock.sleep,
                                on_tick=ticks)
        controller.aim(np.radians([10.0, 5.0]))
        before = len(ticks.records)
        controller.hold(0.05)
        held = ticks.records[before:]
        controller.aim(np.zeros(2))
    t_s = np.array([r.t_s for r in ticks.records])
    np.testing.assert_allclose(np.diff(t_s), 0.01, atol=1e-6)
    assert len(held) == 5 and not any(r.wrote for r in held)
    after = ticks.records[before + len(held)]
    assert after.wrote and after.t_s == pytest.approx(held[0].t_s + 0.05, abs=1e-6)


def test_an_unreachable_goal_fails_before_anything_is_sent():
    settings = _settings()
    pantilt = pantilt_from_settings(settings)
    with driver_from_settings(settings, port="sim") as driver:
        driver.link.sim.clear_logs()
        controller = Controller(settings, driver, pantilt)
        with pytest.raises(UnreachableTarget, match="tilt"):
            controller.aim(np.radians([0.0, 89.0]))
        assert driver.link.sim.goal_log(settings.tilt.servo_id) == []


@pytest.mark.parametrize("policy", ["hold", "release"])
def test_ctrl_c_mid_move_stops_within_a_tick_in_the_policy_state_with_the_log_flushed(
        tmp_path, policy):
    settings = _settings(bus={"on_exit": policy})
    pantilt = pantilt_from_settings(settings)
    path = tmp_path / "ticks.csv"
    ticks = Ticks(interrupt_at=12)
    with VirtualBus(settings.sim, settings.bus.baud) as bus:
        with pytest.raises(KeyboardInterrupt), TickLog(path) as log, \
                driver_from_settings(settings, port=bus.port) as driver:
            bus.clear_logs()
            controller = Controller(settings, driver, pantilt, log=log, on_tick=ticks)
            controller.aim(np.radians([90.0, 40.0]), speed_rad_s=math.radians(60.0))
        pan_goals = bus.goal_log(settings.pan.servo_id)
        torque = [bus.read_register(j.servo_id, "Torque Enable") for j in settings.joints]
        present = [bus.read_register(j.servo_id, "Present Position") for j in settings.joints]
        time.sleep(0.05)
        later = [bus.read_register(j.servo_id, "Present Position") for j in settings.joints]
    table = read_tick_log(path)
    assert len(table["t_s"]) == 12
    np.testing.assert_array_equal(table["pan_goal_ticks"], ticks.sent[:, 0])
    assert present == later  # stopped
    if policy == "hold":
        assert torque == [1, 1]
        # The 12 streamed goals, then the driver's hold-where-you-are goal.
        assert pan_goals[:12] == ticks.sent[:, 0].tolist() and len(pan_goals) == 13
        assert pan_goals[-1] == present[0]
    else:
        assert torque == [0, 0]
        assert pan_goals == ticks.sent[:, 0].tolist()
    # Stopped within one tick of motion of the last streamed goal.
    max_step = settings.pan.max_speed_rad_s / settings.controller.rate_hz / _rad_per_tick(
        settings)
    assert abs(present[0] - ticks.sent[-1, 0]) <= max_step + 1


@pytest.mark.parametrize("policy", ["hold", "release"])
@pytest.mark.parametrize("failure", ["hardware_error", BusError, BrokenPipeError])
def test_an_error_mid_move_leaves_the_policy_state_and_a_complete_log(tmp_path, policy,
                                                                      failure):
    settings = _settings(bus={"on_exit": policy})
    pantilt = pantilt_from_settings(settings)
    path = tmp_path / "ticks.csv"
    records = []
    with VirtualBus(settings.sim, settings.bus.baud) as bus:

        def hook(record):
            records.append(record)
            if len(records) == 10:
                if failure == "hardware_error":  # overheating: torque off, alert on
                    bus.latch_hardware_error(settings.pan.servo_id, 0x04)
                else:
                    raise failure("from inside the tick")

        expected = ServoError if failure == "hardware_error" else failure
        with pytest.raises(expected), TickLog(path) as log, \
                driver_from_settings(settings, port=bus.port) as driver:
            controller = Controller(settings, driver, pantilt, log=log, on_tick=hook)
            controller.aim(np.radians([90.0, 40.0]), speed_rad_s=math.radians(60.0))
        torque = [bus.read_register(j.servo_id, "Torque Enable") for j in settings.joints]
        goals = [bus.goal_log(j.servo_id) for j in settings.joints]
    table = read_tick_log(path)
    assert len(table["t_s"]) == len(records) >= 10
    np.testing.assert_array_equal(table["tilt_goal_ticks"], [r.goal_ticks[1] for r in records])
    if policy == "release":
        assert torque == [0, 0]
    elif failure == "hardware_error":
        assert torque == [0, 1]  # the fault turned the pan off; the tilt holds
    else:
        assert torque == [1, 1]
    # The servos got the streamed goals (and, to hold, where they stood), all in limits.
    sent = np.array([r.goal_ticks for r in records if r.wrote])
    for axis, joint_goals in enumerate(goals):
        assert joint_goals[:len(sent)] == sent[:, axis].tolist()
        assert len(joint_goals) <= len(sent) + (policy == "hold")
        assert driver.min_ticks[axis] <= min(joint_goals)
        assert max(joint_goals) <= driver.max_ticks[axis]


def test_track_follows_a_scripted_stream_smoothly_and_settles_on_the_last_target():
    settings = _settings()
    pantilt = pantilt_from_settings(settings)
    points = [np.array([2.0, 0.5, 0.3]), np.array([1.0, -1.0, 0.5]), np.array([0.5, 1.5, 1.0])]
    stream = [points[0], *[None] * 15, points[1], *[None] * 8, points[2]]
    ticks = Ticks()
    with driver_from_settings(settings, port="sim") as driver:
        controller = Controller(settings, driver, pantilt, on_tick=ticks)
        result = controller.track(iter(stream))
    assert result.targets == 3 and result.settled
    np.testing.assert_array_equal(result.target, points[2])
    assert result.pointing_error_rad <= _rad_per_tick(settings)
    # Retargets mid-move, yet the commanded joint velocity stays continuous:
    # within the speed limits, and changing by no more than the acceleration
    # limit allows between ticks (skipped ticks included).
    written = [r for r in ticks.records if r.wrote]
    t_s = np.array([r.t_s for r in written])
    cmd = np.array([r.cmd_rad for r in written])
    velocity = np.diff(cmd, axis=0) / np.diff(t_s)[:, None]
    accel = np.diff(velocity, axis=0) / (0.5 * (t_s[2:] - t_s[:-2]))[:, None]
    speed_limit = np.array([j.max_speed_rad_s for j in settings.joints])
    accel_limit = np.array([j.max_accel_rad_s2 for j in settings.joints])
    assert np.all(np.abs(velocity) <= speed_limit * 1.001)
    assert np.all(np.abs(accel) <= accel_limit * 1.05)
    assert result.stats.ticks >= len(stream)


SOLVED_IN: list[str] = []


class SpyPanTilt(PanTilt):
    """The unit's kinematics, noting the thread each solve runs in."""

    def solve(self, *args, **kwargs):
        SOLVED_IN.append(threading.current_thread().name)
        return super().solve(*args, **kwargs)


def test_track_solves_off_the_tick_thread_and_aims_an_unreachable_target_at_the_best_angles():
    # The clamped solve of an out-of-reach target takes tens of ms: not on the tick.
    settings = _settings()
    base = pantilt_from_settings(settings)
    pantilt = SpyPanTilt(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base)})
    target = np.array([0.0, 0.0, 5.0])  # overhead: beyond the tilt limit
    best_rad, best_error_rad = base.solve(target, near=np.zeros(2), clamp=True)
    SOLVED_IN.clear()
    with driver_from_settings(settings, port="sim") as driver:
        controller = Controller(settings, driver, pantilt)
        result = controller.track(iter([target]))
    assert SOLVED_IN and threading.main_thread().name not in SOLVED_IN
    assert result.settled
    np.testing.assert_allclose(result.goal_rad, best_rad, atol=1e-12)
    assert result.pointing_error_rad == pytest.approx(float(best_error_rad), abs=0.01)


class OvershootMove:
    """A straight joint move that bulges ``bulge_rad`` (2,) past its goal midway."""

    def __init__(self, start_rad, goal_rad, duration_s, bulge_rad):
        self.start_rad = np.asarray(start_rad, dtype=float)
        self.goal_rad = np.asarray(goal_rad, dtype=float)
        self.duration_s = duration_s
        self.bulge_rad = np.asarray(bulge_rad, dtype=float)

    def _s(self, t_s):
        return np.clip(np.asarray(t_s, dtype=float) / self.duration_s, 0.0, 1.0)[..., None]

    def sample(self, t_s):
        s = self._s(t_s)
        return (self.start_rad + (self.goal_rad - self.start_rad) * s
                + self.bulge_rad * np.sin(math.pi * s))

    def velocity(self, t_s):
        s = self._s(t_s)
        return ((self.goal_rad - self.start_rad)
                + self.bulge_rad * math.pi * np.cos(math.pi * s)) / self.duration_s


def test_a_tracking_move_that_overshoots_a_limit_is_clipped_and_stands_there():
    settings = _settings()
    pantilt = pantilt_from_settings(settings)
    upper_rad = settings.pan.max_rad
    goal_rad = np.array([upper_rad - math.radians(5.0), 0.0])
    bulge_rad = np.array([math.radians(120.0), 0.0])
    # The clipped velocity: zero on the joint standing at its limit, as planned elsewhere.
    clipped = controller_module._Clipped(OvershootMove(np.zeros(2), goal_rad, 1.0, bulge_rad),
                                         np.array([j.min_rad for j in settings.joints]),
                                         np.array([j.max_rad for j in settings.joints]))
    t_s = np.linspace(0.0, 1.0, 101)
    raw = clipped.move.sample(t_s)
    over = raw[:, 0] > upper_rad
    assert over.any() and not over.all()
    np.testing.assert_array_equal(clipped.sample(t_s)[over, 0], upper_rad)
    np.testing.assert_array_equal(clipped.velocity(t_s)[over, 0], 0.0)
    np.testing.assert_array_equal(clipped.velocity(t_s)[~over], clipped.move.velocity(t_s)[~over])
    np.testing.assert_array_equal(clipped.velocity(t_s)[:, 1], clipped.move.velocity(t_s)[:, 1])
    # On the bus: a track whose plan overshoots never sends a goal beyond the limit.
    rotation = pantilt.forward(goal_rad[0], goal_rad[1])
    target = rotation[:3, 3] + 2.0 * rotation[:3, 0]
    ticks = Ticks()
    with driver_from_settings(settings, port="sim") as driver:
        driver.link.sim.clear_logs()
        controller = Controller(settings, driver, pantilt, on_tick=ticks)
        controller.plan = lambda goal, start_rad, **_: OvershootMove(start_rad, goal, 1.0,
                                                                     bulge_rad)
        result = controller.track(iter([target]))
        pan_goals = np.array(driver.link.sim.goal_log(settings.pan.servo_id))
        max_ticks = driver.max_ticks[0]
    assert result.settled
    np.testing.assert_allclose(result.goal_rad, goal_rad, atol=1e-9)
    cmd_pan = np.array([r.cmd_rad[0] for r in ticks.records if r.wrote])
    assert cmd_pan.max() == upper_rad and np.sum(cmd_pan == upper_rad) > 1
    assert pan_goals.max() <= max_ticks


def test_polled_delivers_the_newest_item_and_ends_after_the_last():
    import threading

    release = threading.Event()

    def source():
        yield 1
        yield 2
        release.wait(5.0)
        yield 3

    stream = controller_module.polled(source())
    deadline = time.monotonic() + 5.0
    first = None
    while first is None and time.monotonic() < deadline:
        first = next(stream)
    assert first in (1, 2)
    if first == 1:
        while (item := next(stream)) is None:
            pass
        assert item == 2
    assert next(stream) is None
    release.set()
    rest = list(stream)
    assert [item for item in rest if item is not None] == [3]


def test_polled_re_raises_what_the_source_raised():
    def source():
        yield 1
        raise OSError("socket closed")

    stream = controller_module.polled(source())
    deadline = time.monotonic() + 5.0
    with pytest.raises(OSError, match="socket closed"):
        while time.monotonic() < deadline:
            next(stream)


@pytest.fixture(params=["sim", pytest.param("hardware", marks=pytest.mark.hardware)])
def unit(request):
    """(settings, port, tolerance in ticks): the virtual bus, or the adapter that
    ``BORESIGHT_PORT`` names with the unit of the config (moves at most 5 degrees)."""
    if request.param == "sim":
        yield _settings(), "sim", 1
        return
    port = os.environ.get("BORESIGHT_PORT")
    if not port:
        pytest.skip("set BORESIGHT_PORT to a Dynamixel adapter to run on hardware")
    yield config.load(), port, 8  # a loaded servo may stop a few ticks short


def test_aim_a_few_degrees_from_where_it_stands(unit):
    settings, port, tolerance_ticks = unit
    pantilt = pantilt_from_settings(settings)
    with driver_from_settings(settings, port=port) as driver:
        controller = Controller(settings, driver, pantilt)
        start = controller.commanded_rad
        goal = start + np.radians([5.0, -5.0]) * np.where(start > 0, -1.0, 1.0)
        result = controller.aim(goal, speed_rad_s=math.radians(30.0))
        back = controller.aim(start, speed_rad_s=math.radians(30.0))
    for outcome in (result, back):
        assert np.all(np.abs(outcome.present_ticks - outcome.goal_ticks) <= tolerance_ticks)
        assert outcome.pointing_error_rad <= 2 * tolerance_ticks * _rad_per_tick(settings)
    assert result.stats.writes >= 1 and back.stats.writes >= 1
