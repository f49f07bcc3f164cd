"""The fixed-tick controller: stream a planned move to the servos and check where they went.

The loop runs on absolute deadlines ``t0 + k / rate_hz`` of a monotonic clock, so
it never drifts. It sleeps coarsely until shortly before a deadline and spins
the rest (``spin_s``), because ``time.sleep`` overshoots by 0.1-0.4 ms. A tick
whose work runs past the next deadline is an *overrun*: the loop then skips to
the first deadline still ahead instead of catching up with a burst of writes,
and the skipped deadlines are counted. One schedule runs through consecutive
primitives (a move, its settling, a dwell, the next move): each begins at the
next deadline, never right after the previous one's last tick.

Each tick of a move commands the sample due one tick later (the servos, with
their profile off, reach a streamed goal within about a tick, so they follow
the plan on time), converts it to ticks and sends it in one sync write; every
``bus.read_every_ticks`` ticks it reads the present state back.

The primitives, shared by ``aim``, ``home``, ``track`` and scripted runs:

- :meth:`Controller.plan` and :meth:`Controller.check_move`: a move from the
  commanded state, checked against the limits at every tick before it starts;
- :meth:`Controller.follow`: stream one move to its end;
- :meth:`Controller.hold`: keep the goal and read back for a while (a dwell);
- :meth:`Controller.settle`: read back until within tolerance of the goal, or a
  timeout, and measure the residual pointing error;
- :meth:`Controller.aim` = plan + check + follow + settle; :meth:`Controller.track`
  retargets on every target a stream delivers.

Every tick produces a :class:`~boresight.telemetry.TickRecord`, written to the
``log`` and passed to the ``on_tick`` hook (progress displays; tests). Loop
statistics (:class:`LoopStats`) accumulate in :attr:`Controller.stats`, and each
result carries those of its own call. A Ctrl-C or error simply propagates: the
driver's ``__exit__`` applies the torque policy, the log's ``__exit__`` flushes.
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from array import array
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np

from boresight import config
from boresight.telemetry import TickLog, TickRecord
from boresight.trajectory import plan_move

#: Default spin before each deadline, s: covers time.sleep's usual overshoot.
DEFAULT_SPIN_S = 0.0005
# Tracking: first guess of a plan's time, s; the takeover tick lies this factor
# times the slowest recent plan ahead; per plan the remembered time decays so.
_INITIAL_PLAN_S = 0.02
_PLAN_MARGIN = 1.5
_PLAN_DECAY = 0.9
_SWITCH_INTERVAL_S = 1e-4

T = TypeVar("T")


class MoveLike(Protocol):
    """What :meth:`Controller.follow` needs of a move (``trajectory.Move`` has it)."""

    duration_s: float
    goal_rad: np.ndarray

    def sample(self, t_s: Any) -> np.ndarray:
        """(pan, tilt) at move times ``t_s`` (...,) s -> (..., 2) rad."""

    def velocity(self, t_s: Any) -> np.ndarray:
        """Joint velocity at move times ``t_s`` (...,) s -> (..., 2) rad/s."""


@dataclass(frozen=True)
class LoopStats:
    """Statistics of the tick loop over some span of ticks.

    Attributes
    ----------
    rate_hz : float
        Configured tick rate, Hz.
    ticks : int
        Ticks that ran.
    overruns : int
        Ticks whose work ran past the next deadline.
    skipped_ticks : int
        Deadlines skipped because of overruns (never caught up).
    jitter_p50_s, jitter_p99_s, jitter_max_s : float
        Lateness of the tick start after its deadline (median, 99th percentile,
        maximum), s; 0 when no tick waited.
    reads, writes : int
        Present-state reads and goal sync writes sent.
    retries : int
        Communication retries the driver needed.
    cpu_per_tick_s : float
        Mean CPU time of a tick's work (sleeping and spinning excluded), s:
        sampling, conversion, logging and the SDK calls.
    """

    rate_hz: float
    ticks: int
    overruns: int
    skipped_ticks: int
    jitter_p50_s: float
    jitter_p99_s: float
    jitter_max_s: float
    reads: int
    writes: int
    retries: int
    cpu_per_tick_s: float

    def as_dict(self) -> dict[str, float | int]:
        """JSON-ready figures, jitter and CPU time in ms."""
        return {"rate_hz": self.rate_hz, "ticks": self.ticks, "overruns": self.overruns,
                "skipped_ticks": self.skipped_ticks,
                "jitter_p50_ms": self.jitter_p50_s * 1e3,
                "jitter_p99_ms": self.jitter_p99_s * 1e3,
                "jitter_max_ms": self.jitter_max_s * 1e3,
                "reads": self.reads, "writes": self.writes, "retries": self.retries,
                "cpu_per_tick_ms": self.cpu_per_tick_s * 1e3}

    def text(self) -> str:
        """One line for people."""
        return (f"{self.ticks} ticks at {self.rate_hz:g} Hz, {self.overruns} overruns "
                f"({self.skipped_ticks} skipped), jitter p50 {self.jitter_p50_s * 1e3:.3f} ms "
                f"p99 {self.jitter_p99_s * 1e3:.3f} ms max {self.jitter_max_s * 1e3:.3f} ms, "
                f"{self.retries} retries")


@dataclass(frozen=True)
class _TickerMark:
    """The :class:`Ticker` counters at one moment (jitters: samples recorded)."""

    ticks: int
    overruns: int
    skipped: int
    jitters: int
    cpu_s: float


class Ticker:
    """A fixed-rate schedule on absolute deadlines with precise sleeping.

    Parameters
    ----------
    rate_hz : float
        Tick rate, Hz.
    clock : callable () -> float
        Monotonic clock, s.
    sleep : callable (float) -> None
        Coarse sleep, s (``time.sleep``; a fake clock's sleep in tests).
    spin_s : float
        Stop the coarse sleep this long before a deadline and spin on ``clock``, s.
    cpu_clock : callable () -> float
        CPU clock of this thread, s, for the work time of a tick.

    Use: :meth:`start` begins tick 0; after a tick's work, :meth:`wait`
    returns at the start of the next tick that is due; :meth:`stop` ends the
    last tick of a span. :attr:`index` is the tick's number since :meth:`start`
    and :attr:`elapsed_s` its deadline since then. A span started after
    :meth:`stop` keeps the schedule: its tick 0 is the next deadline, so
    consecutive spans (a move, then settling) tick at the fixed rate with no
    back-to-back ticks between them. Counters accumulate over every span.
    """

    def __init__(self, rate_hz: float, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, spin_s: float = DEFAULT_SPIN_S,
                 cpu_clock: Callable[[], float] = time.thread_time):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"tick rate must be finite and > 0 Hz, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self._clock = clock
        self._sleep = sleep
        self._spin_s = spin_s
        self._cpu_clock = cpu_clock
        self.t0 = 0.0
        self.index = 0
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0
        self.jitter_s = array("d")
        self.cpu_s = 0.0
        self._cpu_at_start = 0.0
        self._next_s: float | None = None  # after stop(): the next deadline, s

    @property
    def elapsed_s(self) -> float:
        """The current tick's deadline, s since :meth:`start`."""
        return self.index / self.rate_hz

    def start(self) -> None:
        """Begin tick 0: at the next deadline of the schedule :meth:`stop` ended,
        or now (on the first start, or if that deadline has passed)."""
        now = self._clock()
        if self._next_s is not None and now < self._next_s:
            self._sleep_until(now, self._next_s)
            self.t0 = self._next_s
        else:
            self.t0 = now
        self._next_s = None
        self.index = 0
        self.ticks += 1
        self._cpu_at_start = self._cpu_clock()

    def stop(self) -> None:
        """End the current tick's work (the last of a span) and remember the next
        deadline for :meth:`start`."""
        self.cpu_s += self._cpu_clock() - self._cpu_at_start
        self._next_s = self.t0 + (self.index + 1) / self.rate_hz

    def wait(self) -> None:
        """End the current tick's work and sleep until the next tick is due.

        If the work ran past the next deadline, count an overrun and skip to the
        first deadline still ahead.
        """
        self.cpu_s += self._cpu_clock() - self._cpu_at_start
        now = self._clock()
        index = self.index + 1
        if now > self.t0 + index / self.rate_hz:
            self.overruns += 1
            ahead = math.floor((now - self.t0) * self.rate_hz) + 1
            self.skipped += ahead - index
            index = ahead
        self._sleep_until(now, self.t0 + index / self.rate_hz)
        self.index = index
        self.ticks += 1
        self._cpu_at_start = self._cpu_clock()

    def _sleep_until(self, now: float, deadline: float) -> None:
        """Sleep coarsely, then spin, until ``deadline``; record the lateness."""
        remaining = deadline - now
        if remaining > self._spin_s:
            self._sleep(remaining - self._spin_s)
        woke = self._clock()
        while woke < deadline:
            woke = self._clock()
        self.jitter_s.append(woke - deadline)

    def mark(self) -> _TickerMark:
        """The counters now, for :meth:`since`."""
        return _TickerMark(self.ticks, self.overruns, self.skipped, len(self.jitter_s),
                           self.cpu_s)

    def since(self, mark: _TickerMark) -> tuple[int, int, int, np.ndarray, float]:
        """``(ticks, overruns, skipped, jitter_s, cpu_s)`` since ``mark``."""
        jitter = np.frombuffer(self.jitter_s, dtype=float)[mark.jitters:]
        return (self.ticks - mark.ticks, self.overruns - mark.overruns,
                self.skipped - mark.skipped, jitter, self.cpu_s - mark.cpu_s)


@dataclass(frozen=True)
class AimResult:
    """How an aim (or the end of a track) went.

    Attributes
    ----------
    goal_rad : numpy.ndarray, shape (2,)
        The final goal (pan, tilt), rad.
    goal_ticks : numpy.ndarray, shape (2,), int
        The final goal, ticks.
    present_rad : numpy.ndarray, shape (2,)
        Read-back (pan, tilt) at the end, rad.
    present_ticks : numpy.ndarray, shape (2,), int
        Read-back Present Position at the end, ticks.
    pointing_error_rad : float
        Angle between the read-back boresight (forward kinematics) and the line
        to the target, or, for a joint-angle aim, the goal's boresight, rad.
    settled : bool
        Within ``controller.settle_tolerance_ticks`` of the goal on every joint
        before ``controller.settle_timeout_s`` past the planned end.
    planned_duration_s : float
        Planned time of the (last) move, s.
    duration_s : float
        From the first tick to settled (or the timeout), on the controller's clock, s.
    target : numpy.ndarray, shape (3,), or None
        The (last) target point, world frame, m.
    targets : int
        Targets taken (1 for a point aim, 0 for a joint-angle aim).
    stats : LoopStats
        Loop statistics of this call.
    """

    goal_rad: np.ndarray
    goal_ticks: np.ndarray
    present_rad: np.ndarray
    present_ticks: np.ndarray
    pointing_error_rad: float
    settled: bool
    planned_duration_s: float
    duration_s: float
    target: np.ndarray | None
    targets: int
    stats: LoopStats

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: angles in degrees, the loop statistics flattened in."""
        data: dict[str, Any] = {
            "goal_pan_deg": math.degrees(self.goal_rad[0]),
            "goal_tilt_deg": math.degrees(self.goal_rad[1]),
            "present_pan_deg": math.degrees(self.present_rad[0]),
            "present_tilt_deg": math.degrees(self.present_rad[1]),
            "goal_ticks": [int(v) for v in self.goal_ticks],
            "present_ticks": [int(v) for v in self.present_ticks],
            "pointing_error_deg": math.degrees(self.pointing_error_rad),
            "settled": self.settled,
            "planned_duration_s": self.planned_duration_s,
            "duration_s": self.duration_s,
            "target_m": None if self.target is None else [float(v) for v in self.target],
            "targets": self.targets,
        }
        data.update(self.stats.as_dict())
        return data


class Controller:
    """The fixed-tick loop over a driver.

    Parameters
    ----------
    settings : config.Settings
        Uses ``controller`` (rate, settle tolerance and timeout), ``motion``
        (default profile and boresight limits), the joints' speed and
        acceleration limits, and ``bus.read_every_ticks``.
    driver : boresight.dynamixel.Driver
        An entered driver.
    pantilt : boresight.kinematics.PanTilt
        The unit's kinematics.
    clock : callable () -> float
        Monotonic clock, s.
    sleep : callable (float) -> None
        Coarse sleep, s (inject with a fake ``clock``).
    spin_s : float
        Spin this long before each deadline instead of sleeping, s.
    log : TickLog or None
        Gets one row per tick. The caller opens and closes it.
    on_tick : callable (TickRecord) -> None, or None
        Called after every tick (after the log row is written).
    """

    def __init__(self, settings: config.Settings, driver, pantilt,
                 clock: Callable[[], float] = time.monotonic, *,
                 sleep: Callable[[float], None] = time.sleep, spin_s: float = DEFAULT_SPIN_S,
                 log: TickLog | None = None,
                 on_tick: Callable[[TickRecord], None] | None = None):
        self.settings = settings
        self.driver = driver
        self.pantilt = pantilt
        self.log = log
        self.on_tick = on_tick
        self.ticker = Ticker(settings.controller.rate_hz, clock=clock, sleep=sleep,
                             spin_s=spin_s)
        self._clock = clock
        self._read_every = settings.bus.read_every_ticks
        self._tolerance_ticks = settings.controller.settle_tolerance_ticks
        self._lower_rad = np.array([j.min_rad for j in settings.joints])
        self._upper_rad = np.array([j.max_rad for j in settings.joints])
        self._commanded_rad: np.ndarray | None = None
        self._goal_ticks: np.ndarray | None = None
        self._present = None
        self._session_t0: float | None = None
        self._reads = 0
        self._writes = 0
        self._start_mark = self._mark()

    # --- state -------------------------------------------------------------------

    @property
    def stats(self) -> LoopStats:
        """Loop statistics since the controller was made."""
        return self._stats_since(self._start_mark)

    @property
    def commanded_rad(self) -> np.ndarray:
        """The commanded (pan, tilt), rad: the last sample sent, or, before the first
        move, the read-back position (clamped into the limits, so a move from a
        servo parked beyond a limit starts at that limit)."""
        if self._commanded_rad is None:
            present = self._read()
            self._commanded_rad = np.clip(present.position_rad, self._lower_rad,
                                          self._upper_rad)
        return self._commanded_rad.copy()

    # --- planning ----------------------------------------------------------------

    def plan(self, goal_rad, *, profile: str | None = None, speed_rad_s: float | None = None,
             duration_s: float | None = None, start_rad=None,
             start_velocity_rad_s=None) -> MoveLike:
        """A move to ``goal_rad`` under the configured limits.

        Parameters
        ----------
        goal_rad : array_like, shape (2,)
            Goal (pan, tilt), rad.
        profile : str or None
            ``"trapezoid"`` or ``"minimum_jerk"`` (default ``motion.profile``).
        speed_rad_s : float or None
            Boresight angular speed limit, rad/s (default ``motion.speed_rad_s``).
        duration_s : float or None
            Fixed move time, s, instead of the speed limit.
        start_rad : array_like, shape (2,), or None
            Start (pan, tilt), rad (default: :attr:`commanded_rad`).
        start_velocity_rad_s : array_like, shape (2,), or None
            Joint velocity at the start, rad/s (default: at rest).

        Raises
        ------
        UnreachableTarget
            The goal is outside the joint limits.
        """
        goal = np.asarray(goal_rad, dtype=float)
        self.pantilt.check_limits(goal)
        return plan_from_settings(
            self.settings, self.pantilt, self.commanded_rad if start_rad is None else start_rad,
            goal, profile=profile, speed_rad_s=speed_rad_s, duration_s=duration_s,
            start_velocity_rad_s=start_velocity_rad_s)

    def tick_times_s(self, move: MoveLike) -> np.ndarray:
        """The move times :meth:`follow` samples, s, shape (ticks,) (:func:`tick_times_s`)."""
        return tick_times_s(move.duration_s, self.ticker.rate_hz)

    def check_move(self, move: MoveLike) -> np.ndarray:
        """The samples :meth:`follow` would send, (ticks, 2) rad, after checking
        them against the joint limits.

        Raises
        ------
        UnreachableTarget
            A sample is outside the joint limits.
        """
        samples_rad = np.asarray(move.sample(self.tick_times_s(move)), dtype=float)
        self.pantilt.check_limits(samples_rad)
        return samples_rad

    # --- the loop ----------------------------------------------------------------

    def follow(self, move: MoveLike) -> None:
        """Stream ``move`` from the commanded state to its end, one sample per tick.

        The samples are computed and limit-checked (:meth:`check_move`) before
        the first tick, so a tick only indexes them. Returns after the tick that
        sent the move's end (the servos get there about a tick later;
        :meth:`settle` waits for them).

        Raises
        ------
        UnreachableTarget
            A sample is outside the joint limits (nothing is sent).
        """
        samples_rad = self.check_move(move)
        last = len(samples_rad) - 1

        def step() -> bool:
            i = min(self.ticker.index, last)
            self._tick(samples_rad[i])
            return i < last

        self._loop(step)

    def hold(self, duration_s: float) -> None:
        """Keep the standing goal for ``duration_s`` (s; whole ticks, at least one),
        reading back as configured: the next primitive starts ``duration_s`` after
        the hold's first tick, as a move of that duration would."""
        last = len(tick_times_s(duration_s, self.ticker.rate_hz)) - 1

        def step() -> bool:
            self._tick()
            return self.ticker.index < last

        self._ensure_goal()
        self._loop(step)

    def settle(self, target=None) -> AimResult:
        """Read back every tick until every joint is within the settle tolerance of
        the standing goal, or ``controller.settle_timeout_s`` has passed.

        Parameters
        ----------
        target : array_like, shape (3,), or None
            Target point, world frame, m, for the pointing error; None measures it
            against the boresight of the commanded angles.
        """
        return self._settle(target, 0.0, self._clock(), None, self._mark())

    def _settle(self, target, planned_duration_s: float, started_at: float,
                targets: int | None, mark) -> AimResult:
        """:meth:`settle`, with the calling primitive's plan time, clock time of its
        first tick, targets taken and stats mark for the result."""
        self._ensure_goal()
        timeout_s = self.settings.controller.settle_timeout_s
        settled = False

        def step() -> bool:
            nonlocal settled
            present = self._tick(read=True)
            settled = bool(np.all(np.abs(present.position_ticks - self._goal_ticks)
                                  <= self._tolerance_ticks))
            return not settled and self.ticker.elapsed_s < timeout_s

        self._loop(step)
        present = self._present
        goal_rad = self._commanded_rad.copy()
        if target is None:
            error_rad = _angle_between(self._boresight(present.position_rad),
                                       self._boresight(goal_rad))
        else:
            target = np.asarray(target, dtype=float)
            error_rad = float(self.pantilt.pointing_error(present.position_rad, target))
        return AimResult(
            goal_rad=goal_rad, goal_ticks=self._goal_ticks.copy(),
            present_rad=np.asarray(present.position_rad, dtype=float).copy(),
            present_ticks=np.asarray(present.position_ticks).copy(),
            pointing_error_rad=error_rad, settled=settled,
            planned_duration_s=planned_duration_s,
            duration_s=self._clock() - started_at, target=target,
            targets=(0 if target is None else 1) if targets is None else targets,
            stats=self._stats_since(mark))

    def aim(self, goal_rad, *, profile: str | None = None, speed_rad_s: float | None = None,
            duration_s: float | None = None, target=None) -> AimResult:
        """Move to joint angles ``goal_rad`` and wait until settled.

        Parameters
        ----------
        goal_rad : array_like, shape (2,)
            Goal (pan, tilt), rad.
        profile, speed_rad_s, duration_s
            As for :meth:`plan`.
        target : array_like, shape (3,), or None
            The target point the goal was solved for (world frame, m): the residual
            pointing error is measured against it.

        Raises
        ------
        UnreachableTarget
            Goal or any sample outside the joint limits (before anything moves).
        """
        mark = self._mark()
        started_at = self._clock()
        move = self.plan(goal_rad, profile=profile, speed_rad_s=speed_rad_s,
                         duration_s=duration_s)
        self.follow(move)
        return self._settle(target, move.duration_s, started_at, None, mark)

    def aim_at(self, target, *, profile: str | None = None, speed_rad_s: float | None = None,
               duration_s: float | None = None) -> AimResult:
        """Aim the boresight at ``target`` (world frame, m, shape (3,)).

        The goal is the solution on the branch nearest the commanded angles.
        """
        target = np.asarray(target, dtype=float)
        goal_rad = self.pantilt.solve(target, near=self.commanded_rad)
        return self.aim(goal_rad, profile=profile, speed_rad_s=speed_rad_s,
                        duration_s=duration_s, target=target)

    def track(self, targets: Iterable, *, profile: str | None = None,
              speed_rad_s: float | None = None) -> AimResult:
        """Follow a stream of target points, retargeting on each.

        Parameters
        ----------
        targets : iterable
            Polled once per tick, so it must not block: each item is a target
            point (world frame, m, shape (3,)) or None for "nothing new this tick".
            Wrap a blocking source (stdin, a socket) in :func:`polled`.
        profile, speed_rad_s
            As for :meth:`plan`.

        Solving a target and planning the move to it take longer than a tick,
        so they run in a background thread while the loop keeps streaming the
        current move: a new target's move starts from the commanded state and
        velocity at a *takeover tick* a little ahead (the measured planning
        time, with margin), so the commanded trajectory has no jump in position
        or velocity (a plan that is not ready at its takeover tick is waited
        for). Targets that arrive while a plan is under way are superseded by
        the newest. A target
        beyond the limits is aimed at the reachable angles that point best at
        it, and every sample is clipped into the limits (a blend from a fast
        state may overshoot a limit near the goal; the clipped joint waits at
        the limit), so no goal outside them is ever sent. When the
        stream ends, the move to the last target is finished and settled; the
        result measures the pointing error against that target.
        """
        mark = self._mark()
        started_at = self._clock()
        stream = iter(targets)
        rate_hz = self.ticker.rate_hz
        plan_options = {"profile": profile, "speed_rad_s": speed_rad_s}
        # The commanded trajectory: ``move`` from tick ``origin`` on (tick i sends
        # move.sample((i + 1 - origin) / rate)), None before the first target.
        move: MoveLike | None = None
        origin = 0
        pending = None
        planning = None  # (future of (move, plan time s), takeover tick, target)
        plan_s = _INITIAL_PLAN_S
        count = 0
        ended = False
        last_target = None

        def state_at(tick: int) -> tuple[np.ndarray, np.ndarray]:
            """Commanded angles and velocity at tick ``tick``'s deadline."""
            if move is None:
                return self.commanded_rad, np.zeros(2)
            t_s = (tick - origin) / rate_hz
            return (np.asarray(move.sample(t_s), dtype=float),
                    np.asarray(move.velocity(t_s), dtype=float))

        def timed_plan(target, start_rad, start_velocity_rad_s) -> tuple[MoveLike, float]:
            """The move to ``target`` from the takeover state, and the time it took, s.
            (Solving is planning too: the clamped solve of an unreachable target
            takes tens of ms, so it stays off the tick thread as well.)"""
            began = time.perf_counter()
            goal_rad, _ = self.pantilt.solve(target, near=start_rad, clamp=True)
            planned = self.plan(goal_rad, start_rad=start_rad,
                                start_velocity_rad_s=start_velocity_rad_s, **plan_options)
            return _Clipped(planned, self._lower_rad, self._upper_rad), \
                time.perf_counter() - began

        def step() -> bool:
            nonlocal move, origin, pending, planning, plan_s, count, ended, last_target
            index = self.ticker.index
            if not ended:
                item = next(stream, _END)
                ended = item is _END
                if not ended and item is not None:
                    pending = np.asarray(item, dtype=float)
                    count += 1
            if planning is not None and index + 1 >= planning[1]:
                # Due: take the new move over (waiting for it if the plan is late,
                # which costs an overrun but keeps the trajectory continuous).
                future, origin, last_target = planning
                move, took_s = future.result()
                plan_s = max(_PLAN_DECAY * plan_s, took_s)
                planning = None
            if planning is None and pending is not None:
                takeover = index + 1 + math.ceil(_PLAN_MARGIN * plan_s * rate_hz)
                future = executor.submit(timed_plan, pending, *state_at(takeover))
                planning, pending = (future, takeover, pending), None
            t_s = 0.0 if move is None else min((index + 1 - origin) / rate_hz, move.duration_s)
            done = move is None or t_s >= move.duration_s
            if done and (move is None or np.array_equal(self._commanded_rad, move.goal_rad)):
                self._tick()
            else:
                self._tick(np.asarray(move.sample(t_s), dtype=float))
            return not (ended and planning is None and pending is None and done)

        self._ensure_goal()
        switch_interval_s = sys.getswitchinterval()
        executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="boresight-plan")
        try:
            # The planner holds the GIL for milliseconds; a short switch interval
            # hands it back to the tick loop within its spin margin.
            sys.setswitchinterval(min(switch_interval_s, _SWITCH_INTERVAL_S))
            self._loop(step)
        finally:
            sys.setswitchinterval(switch_interval_s)
            executor.shutdown(wait=False, cancel_futures=True)
        planned_s = 0.0 if move is None else move.duration_s
        return self._settle(last_target, planned_s, started_at, count, mark)

    # --- internals ---------------------------------------------------------------

    def _loop(self, step: Callable[[], bool]) -> None:
        """Run ``step`` once per tick, from the next deadline, until it returns False."""
        self.ticker.start()
        if self._session_t0 is None:
            self._session_t0 = self.ticker.t0
        while step():
            self.ticker.wait()
        self.ticker.stop()

    def _read(self):
        """Read the present state back (counted, and kept as ``_present``)."""
        present = self.driver.read_present()
        self._reads += 1
        self._present = present
        return present

    def _ensure_goal(self) -> None:
        """Before the first move: make the commanded state the standing goal."""
        if self._goal_ticks is None:
            self._goal_ticks = self.driver.write_goals(self.commanded_rad)
            self._writes += 1

    def _tick(self, cmd_rad: np.ndarray | None = None, *, read: bool | None = None):
        """One tick's work: send ``cmd_rad`` (None: keep the standing goal), read
        back if due (or as ``read`` says), log, call the hook.

        Returns the read-back state, or None on a tick without a read.
        """
        if cmd_rad is not None:
            self._goal_ticks = self.driver.write_goals(cmd_rad)
            self._writes += 1
            self._commanded_rad = cmd_rad
        if read is None:
            read = self.ticker.ticks % self._read_every == 0
        present = self._read() if read else None
        if self.log is not None or self.on_tick is not None:
            record = TickRecord(
                t_s=(self.ticker.t0 - self._session_t0) + self.ticker.elapsed_s,
                cmd_rad=self._commanded_rad, goal_ticks=self._goal_ticks,
                present_ticks=None if present is None else present.position_ticks,
                present_rad=None if present is None else present.position_rad,
                wrote=cmd_rad is not None)
            if self.log is not None:
                self.log.write(record)
            if self.on_tick is not None:
                self.on_tick(record)
        return present

    def _boresight(self, angles_rad) -> np.ndarray:
        """The boresight direction (3,) in the world at (pan, tilt) ``angles_rad`` (2,) rad."""
        angles_rad = np.asarray(angles_rad, dtype=float)
        return self.pantilt.forward(angles_rad[0], angles_rad[1])[:3, 0]

    def _mark(self):
        """The counters now, for :meth:`_stats_since`."""
        return (self.ticker.mark(), self._reads, self._writes, self.driver.retries_spent)

    def _stats_since(self, mark) -> LoopStats:
        """Loop statistics of the ticks since ``mark`` (:meth:`_mark`)."""
        ticker_mark, reads, writes, retries = mark
        ticks, overruns, skipped, jitter_s, cpu_s = self.ticker.since(ticker_mark)
        if jitter_s.size:
            p50, p99 = np.percentile(jitter_s, [50.0, 99.0])
            worst = float(jitter_s.max())
        else:
            p50 = p99 = worst = 0.0
        return LoopStats(rate_hz=self.ticker.rate_hz, ticks=ticks, overruns=overruns,
                         skipped_ticks=skipped, jitter_p50_s=float(p50),
                         jitter_p99_s=float(p99), jitter_max_s=worst,
                         reads=self._reads - reads, writes=self._writes - writes,
                         retries=self.driver.retries_spent - retries,
                         cpu_per_tick_s=cpu_s / ticks if ticks else 0.0)


def joint_rate_limits(settings: config.Settings) -> tuple[np.ndarray, np.ndarray]:
    """The joints' (pan, tilt) speed limits, shape (2,) rad/s, and acceleration
    limits, shape (2,) rad/s^2."""
    return (np.array([j.max_speed_rad_s for j in settings.joints]),
            np.array([j.max_accel_rad_s2 for j in settings.joints]))


def plan_from_settings(settings: config.Settings, pantilt, start_rad, goal_rad, *,
                       profile: str | None = None, speed_rad_s: float | None = None,
                       accel_rad_s2: float | None = None, duration_s: float | None = None,
                       start_velocity_rad_s=None):
    """:func:`boresight.trajectory.plan_move` under the settings' joint limits.

    Parameters
    ----------
    settings : config.Settings
        The joints' speed and acceleration limits, and ``motion`` for every
        option given as None.
    pantilt : boresight.kinematics.PanTilt
        The unit's kinematics.
    start_rad, goal_rad : array_like, shape (2,)
        (pan, tilt) at the start and the end, rad (not limit-checked here).
    profile : str or None
        ``"trapezoid"`` or ``"minimum_jerk"`` (default ``motion.profile``).
    speed_rad_s, accel_rad_s2 : float or None
        Boresight angular speed, rad/s, and acceleration, rad/s^2, limits
        (default ``motion.speed_rad_s``, ``motion.accel_rad_s2``).
    duration_s : float or None
        A fixed move time, s, instead of the speed limit.
    start_velocity_rad_s : array_like, shape (2,), or None
        Joint velocity at the start, rad/s (default: at rest).

    Returns
    -------
    boresight.trajectory.Move
    """
    motion = settings.motion
    joint_speed_rad_s, joint_accel_rad_s2 = joint_rate_limits(settings)
    return plan_move(
        pantilt, start_rad, goal_rad,
        joint_speed_rad_s=joint_speed_rad_s, joint_accel_rad_s2=joint_accel_rad_s2,
        speed_rad_s=motion.speed_rad_s if speed_rad_s is None else speed_rad_s,
        accel_rad_s2=motion.accel_rad_s2 if accel_rad_s2 is None else accel_rad_s2,
        profile=motion.profile if profile is None else profile,
        duration_s=duration_s, start_velocity_rad_s=start_velocity_rad_s)


def tick_times_s(duration_s: float, rate_hz: float) -> np.ndarray:
    """The move times :meth:`Controller.follow` samples, s, shape (ticks,): one
    tick ahead of each tick at ``rate_hz`` (Hz), the last exactly ``duration_s``."""
    count = max(1, math.ceil(duration_s * rate_hz - 1e-9))
    times_s = np.arange(1, count + 1) / rate_hz
    times_s[-1] = duration_s
    return times_s


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two 3-vectors, rad (atan2 form: exact near 0)."""
    return float(math.atan2(np.linalg.norm(np.cross(a, b)), float(np.dot(a, b))))


_END = object()


class _Clipped:
    """A tracking move with its samples clipped into the joint limits.

    A retarget blend that starts fast toward a limit may overshoot it (the
    planner avoids that where it can; this is the backstop), and the driver
    refuses a goal beyond a limit. A clipped joint stands at its limit, so its
    velocity there is zero: the next retarget starts from the state actually
    commanded. The goal is inside the limits (``solve(..., clamp=True)``), so
    the move still ends exactly on it.
    """

    def __init__(self, move: MoveLike, lower_rad: np.ndarray, upper_rad: np.ndarray):
        self.move, self.lower_rad, self.upper_rad = move, lower_rad, upper_rad
        self.duration_s = move.duration_s
        self.goal_rad = move.goal_rad

    def sample(self, t_s) -> np.ndarray:
        """(pan, tilt) at ``t_s`` (...,) -> (..., 2), rad, inside the limits."""
        return np.clip(self.move.sample(t_s), self.lower_rad, self.upper_rad)

    def velocity(self, t_s) -> np.ndarray:
        """Joint velocity at ``t_s`` (...,) -> (..., 2), rad/s; 0 where clipped."""
        raw = self.move.sample(t_s)
        inside = (raw >= self.lower_rad) & (raw <= self.upper_rad)
        return np.where(inside, self.move.velocity(t_s), 0.0)


def polled(source: Iterable[T]) -> Iterator[T | None]:
    """Make a blocking iterable (stdin lines, a socket) pollable by :meth:`Controller.track`.

    A daemon thread drains ``source``; each ``next()`` returns the newest item that
    arrived since the previous call (older ones are dropped: a tracker wants the
    latest target) or None if nothing arrived, and ends once ``source`` is
    exhausted and its last item was delivered. An exception in ``source`` is
    re-raised by ``next()``.
    """
    inbox: queue.Queue = queue.Queue()

    def drain() -> None:
        try:
            for item in source:
                inbox.put((item, None))
        except BaseException as error:  # noqa: BLE001 - re-raised in the consumer
            inbox.put((_END, error))
            return
        inbox.put((_END, None))

    threading.Thread(target=drain, name="boresight-targets", daemon=True).start()
    while True:
        newest = None
        try:
            while True:
                item, error = inbox.get_nowait()
                if item is _END:
                    if error is not None:
                        raise error
                    if newest is not None:
                        yield newest
                    return
                newest = item
        except queue.Empty:
            pass
        yield newest
