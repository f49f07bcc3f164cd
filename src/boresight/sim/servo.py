"""One simulated X-series servo: control-table memory, write rules, motion.

The memory is laid out from the model's control table as ``dynamixel-sdk``
ships it (:mod:`boresight.servo_models`); only item *names* appear here, with
the e-Manual's defaults and value ranges. Time comes from an injectable clock,
so unit tests step it by hand.

Motion follows the X-series position profile (e-Manual, Profile Velocity(112)):

- velocity-based (Drive Mode bit 2 = 0): a trapezoid with Profile Velocity as
  cruise speed and Profile Acceleration as acceleration; a triangle when the
  move is too short; a rectangle when Profile Acceleration is 0; a *step*
  (as fast as the servo can) when Profile Velocity is 0. Every speed is capped
  by Velocity Limit and the model's no-load speed. A goal that arrives during a
  move is planned from the present position and velocity.
- time-based (Drive Mode bit 2 = 1): Profile Velocity is the move's duration
  and Profile Acceleration its acceleration time (at most half of it), in ms.

The servo tracks its profile exactly (no following error, no load).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from boresight.codes import (
    BAUD_RATE_BPS,
    EXTENDED_RANGE_TICKS,
    MAX_ID,
    STATUS_ALERT,
    DriveMode,
    OperatingMode,
    StatusError,
)
from boresight.config import SimServoSettings
from boresight.errors import ConfigError
from boresight.servo_models import (
    ACCELERATION_UNIT_RPM2,
    VELOCITY_UNIT_RPM,
    ControlItem,
    ServoModel,
)

#: Addresses below this are the EEPROM area, write-locked while torque is on.
EEPROM_END = 64

# Moving Status bits and profile types (e-Manual).
IN_POSITION = 0x01
PROFILE_ONGOING = 0x02
PROFILE_STEP, PROFILE_RECTANGLE, PROFILE_TRIANGLE, PROFILE_TRAPEZOID = 0, 1, 2, 3

FACTORY_RESET_ALL = 0xFF
FACTORY_RESET_KEEP_ID = 0x01
FACTORY_RESET_KEEP_ID_BAUD = 0x02
CLEAR_MULTI_TURN = bytes([0x01, 0x44, 0x58, 0x4C, 0x22])

READ_ONLY = frozenset({
    "Model Number", "Model Information", "Firmware Version", "Registered Instruction",
    "Hardware Error Status", "Realtime Tick", "Moving", "Moving Status", "Present PWM",
    "Present Load", "Present Current", "Present Velocity", "Present Position",
    "Velocity Trajectory", "Position Trajectory", "Present Input Voltage",
    "Present Temperature", "Backup Ready",
})

SIGNED = frozenset({
    "Homing Offset", "Goal PWM", "Goal Current", "Goal Velocity", "Goal Position",
    "Present PWM", "Present Load", "Present Current", "Present Velocity",
    "Present Position", "Velocity Trajectory", "Position Trajectory",
})

# e-Manual defaults of the X series, then what differs per model.
_DEFAULTS = {
    "ID": 1, "Baud Rate": 1, "Return Delay Time": 250, "Drive Mode": 0, "Operating Mode": 3,
    "Secondary(Shadow) ID": 255, "Protocol Type": 2, "Homing Offset": 0,
    "Moving Threshold": 10, "Temperature Limit": 72, "Max Voltage Limit": 140,
    "Min Voltage Limit": 60, "PWM Limit": 885, "Current Limit": 1193, "Velocity Limit": 265,
    "Max Position Limit": 4095, "Min Position Limit": 0, "Shutdown": 52,
    "Status Return Level": 2, "Velocity I Gain": 1000, "Velocity P Gain": 100,
    "Position D Gain": 4000, "Position I Gain": 0, "Position P Gain": 640,
    "Present Temperature": 30,
}
_MODEL_DEFAULTS = {
    "XM430-W350": {"Temperature Limit": 80, "Max Voltage Limit": 160, "Min Voltage Limit": 95,
                   "Velocity Limit": 200, "Velocity I Gain": 1920, "Position D Gain": 0,
                   "Position P Gain": 800},
    "XM430-W210": {"Temperature Limit": 80, "Max Voltage Limit": 160, "Min Voltage Limit": 95,
                   "Velocity Limit": 330, "Velocity I Gain": 1920, "Position D Gain": 0,
                   "Position P Gain": 800},
    "XL330-M288": {"Temperature Limit": 70, "Max Voltage Limit": 70, "Min Voltage Limit": 35,
                   "Current Limit": 1750, "Velocity Limit": 445, "Position D Gain": 0,
                   "Position P Gain": 400},
}
# Not checked against the XC330-M288's own e-Manual page: taken as its XL330 sibling's.
_MODEL_DEFAULTS["XC330-M288"] = _MODEL_DEFAULTS["XL330-M288"]

# Goal items whose magnitude another register limits (Data Limit Error beyond).
_LIMITED_BY = {"Goal Velocity": "Velocity Limit", "Goal PWM": "PWM Limit",
               "Goal Current": "Current Limit"}

# Fixed value ranges (Data Range Error outside). Items not named take any value
# their size allows; limits that depend on other registers are checked in
# Servo._limit_error (Data Limit Error).
_RANGES = {
    "ID": (0, MAX_ID), "Baud Rate": (min(BAUD_RATE_BPS), max(BAUD_RATE_BPS)),
    "Return Delay Time": (0, 254), "Drive Mode": (0, 13), "Secondary(Shadow) ID": (0, 255),
    "Protocol Type": (1, 2), "Homing Offset": (-1_044_479, 1_044_479),
    "Moving Threshold": (0, 1023), "Temperature Limit": (0, 100), "PWM Limit": (0, 885),
    "Velocity Limit": (0, 2047), "Max Position Limit": (0, 4095),
    "Min Position Limit": (0, 4095), "Torque Enable": (0, 1), "LED": (0, 1),
    "Status Return Level": (0, 2), "Bus Watchdog": (0, 127),
    "Profile Acceleration": (0, 32767), "Profile Velocity": (0, 32767),
    "Velocity I Gain": (0, 16383), "Velocity P Gain": (0, 16383),
    "Position D Gain": (0, 16383), "Position I Gain": (0, 16383),
    "Position P Gain": (0, 16383), "Feedforward 2nd Gain": (0, 16383),
    "Feedforward 1st Gain": (0, 16383),
}


def plan_profile(distance: float, v0: float, v_max: float, a_max: float
                 ) -> list[tuple[float, float]]:
    """Segments ``(duration_s, accel)`` of the fastest move over ``distance``.

    Starting at velocity ``v0`` and ending at rest, never faster than ``v_max``
    nor accelerating harder than ``a_max`` (``inf``: velocity jumps). Units
    are any consistent pair, e.g. ticks, ticks/s, ticks/s^2.
    """
    if math.isinf(a_max):
        return [(abs(distance) / v_max, 0.0)] if distance else []
    segments: list[tuple[float, float]] = []
    direction = 1.0 if distance > 0 or (distance == 0 and v0 > 0) else -1.0
    remaining, u = abs(distance), v0 * direction
    if u < 0:  # moving away from the goal: stop first
        segments.append((-u / a_max, a_max * direction))
        remaining += u * u / (2 * a_max)
        u = 0.0
    if u > v_max:  # too fast: slow down to the cruise speed first
        segments.append(((u - v_max) / a_max, -a_max * direction))
        remaining -= (u * u - v_max * v_max) / (2 * a_max)
        u = v_max
    stopping = u * u / (2 * a_max)
    if stopping > remaining:  # cannot stop in time: overshoot, then come back
        segments.append((u / a_max, -a_max * direction))
        return segments + plan_profile((remaining - stopping) * direction, 0.0, v_max, a_max)
    peak = math.sqrt(a_max * remaining + u * u / 2)
    if peak <= v_max:
        segments += [((peak - u) / a_max, a_max * direction), (peak / a_max, -a_max * direction)]
    else:
        cruise = remaining - (v_max * v_max - u * u) / (2 * a_max) - v_max * v_max / (2 * a_max)
        segments += [((v_max - u) / a_max, a_max * direction), (cruise / v_max, 0.0),
                     (v_max / a_max, -a_max * direction)]
    return [s for s in segments if s[0] > 0]


def evaluate_profile(segments: list[tuple[float, float]], v0: float, t_s: float
                     ) -> tuple[float, float]:
    """Displacement and velocity ``t_s`` into a profile that started at ``v0``."""
    position, velocity = 0.0, v0
    for duration, accel in segments:
        if t_s <= duration:
            return position + velocity * t_s + 0.5 * accel * t_s * t_s, velocity + accel * t_s
        position += velocity * duration + 0.5 * accel * duration * duration
        velocity += accel * duration
        t_s -= duration
    return position, 0.0


@dataclass
class _Move:
    start_s: float
    start_ticks: float
    v0: float
    goal_ticks: int
    segments: list[tuple[float, float]]
    kind: int

    @property
    def duration_s(self) -> float:
        return sum(d for d, _ in self.segments)


@dataclass
class Servo:
    """One simulated servo.

    Attributes
    ----------
    model : ServoModel
        The model it emulates.
    servo_id : int
        Initial ID (the ID register holds the live one).
    firmware : int
        Firmware Version register.
    position_ticks : int or None
        Initial Present Position (default: the model's centre).
    registers : dict of str to int
        Control-table overrides by item name, applied after the defaults.
    clock : callable
        Time source, s (injectable so tests can step time).
    goal_log : list of int
        Every Goal Position the servo accepted, in order.
    """

    model: ServoModel
    servo_id: int = 1
    firmware: int = 52
    position_ticks: int | None = None
    registers: dict[str, int] = field(default_factory=dict)
    clock: Callable[[], float] = time.monotonic
    goal_log: list[int] = field(default_factory=list, init=False)
    memory: bytearray = field(init=False, repr=False)

    @classmethod
    def from_settings(cls, settings: SimServoSettings, clock: Callable[[], float] = time.monotonic,
                      baud_register: int | None = None) -> Servo:
        """A servo as ``[[sim.servos]]`` / ``--servo`` describe it; ``baud_register``
        sets Baud Rate unless the settings do."""
        registers = dict(settings.registers)
        if baud_register is not None:
            registers.setdefault("Baud Rate", baud_register)
        return cls(settings.model, settings.servo_id, settings.firmware,
                   settings.position_ticks, registers, clock)

    def __post_init__(self) -> None:
        table = self.model.control_table
        self._items = sorted(((item.address, item.size, name) for name, item in table.items()),
                             key=lambda entry: entry[0])
        self._indirect = self._indirect_map()
        size = max(address + length for address, length, _ in self._items)
        size = max([size] + [data + 1 for data in self._indirect])
        self.memory = bytearray(size)
        # Which item (first name wins for aliases) owns each address.
        self._owner: dict[int, tuple[int, int, str]] = {}
        for address, length, name in self._items:
            for offset in range(length):
                self._owner.setdefault(address + offset, (address, length, name))
        for data, pointer in self._indirect.items():
            self._owner.setdefault(data, (data, 1, "Indirect Data"))
            for offset in range(2):
                self._owner.setdefault(pointer + offset, (pointer, 2, "Indirect Address"))
        self._registered: tuple[int, bytes] | None = None
        self._move: _Move | None = None
        self._boot_s = self.clock()
        initial = self.model.center_ticks if self.position_ticks is None else self.position_ticks
        self._factory_defaults(FACTORY_RESET_ALL, initial)
        self._apply_overrides()

    # -- memory --------------------------------------------------------------

    def _indirect_map(self) -> dict[int, int]:
        """Indirect Data address -> its Indirect Address register, from the table.

        The SDK's tables name only the first register of each block (and
        aliases at the same address); a block holds as many data bytes as fit
        between its first address register and its first data byte.
        """
        table = self.model.control_table
        mapping: dict[int, int] = {}
        for pointer_name, data_name in (("Indirect Address 1", "Indirect Data 1"),
                                        ("Indirect Address Read", "Indirect Data Read")):
            if pointer_name in table and data_name in table:
                pointer, data = table[pointer_name].address, table[data_name].address
                for n in range((data - pointer) // 2):
                    mapping[data + n] = pointer + 2 * n
        return mapping

    def _item(self, name: str) -> ControlItem:
        return self.model.item(name)

    def has(self, name: str) -> bool:
        """Whether this model has the control-table item ``name``."""
        return name in self.model.control_table

    def get(self, name: str) -> int:
        """The value of item ``name`` (signed where the e-Manual says so)."""
        item = self._item(name)
        return int.from_bytes(self.memory[item.address:item.address + item.size], "little",
                              signed=name in SIGNED)

    def set(self, name: str, value: int) -> None:
        """Store ``value`` in item ``name``, no rules (firmware side and test backdoor)."""
        item = self._item(name)
        value = int(value) & ((1 << (8 * item.size)) - 1)
        self.memory[item.address:item.address + item.size] = value.to_bytes(item.size, "little")

    def poke(self, name: str, value: int) -> None:
        """Test backdoor: set item ``name`` with no rules; a new Present Position
        also ends any move there."""
        if name == "Present Position":
            self.update()
            self._move = None
            self._set_position(value)
        else:
            self.set(name, value)

    def _value(self, name: str, data: bytes) -> int:
        return int.from_bytes(data, "little", signed=name in SIGNED)

    @property
    def id(self) -> int:
        """The live ID register."""
        return self.memory[self._item("ID").address]

    @property
    def baud(self) -> int:
        """Baud rate the servo listens at, bit/s."""
        return BAUD_RATE_BPS.get(self.get("Baud Rate"), 0)

    @property
    def return_delay_s(self) -> float:
        """Return Delay Time, s (2 us units)."""
        return self.get("Return Delay Time") * 2e-6

    @property
    def status_return_level(self) -> int:
        """0: answer Ping only, 1: Ping and reads, 2: everything."""
        return self.get("Status Return Level")

    @property
    def torque_on(self) -> bool:
        return self.get("Torque Enable") == 1

    def error_byte(self, error: int = 0) -> int:
        """A status error byte: ``error`` plus the alert bit while a hardware error is latched."""
        return error | (STATUS_ALERT if self.get("Hardware Error Status") else 0)

    def ping_params(self) -> bytes:
        """Model Number (2 bytes) and Firmware Version, as Ping returns them."""
        return self.get("Model Number").to_bytes(2, "little") + bytes([self.firmware & 0xFF])

    # -- defaults, reset, reboot --------------------------------------------

    def _factory_defaults(self, option: int, position: float) -> None:
        keep = {}
        if option in (FACTORY_RESET_KEEP_ID, FACTORY_RESET_KEEP_ID_BAUD):
            keep["ID"] = self.id
        if option == FACTORY_RESET_KEEP_ID_BAUD:
            keep["Baud Rate"] = self.get("Baud Rate")
        self.memory[:] = bytes(len(self.memory))
        defaults = {**_DEFAULTS, **_MODEL_DEFAULTS.get(self.model.name, {})}
        defaults["Model Number"] = self.model.number
        defaults["Firmware Version"] = self.firmware
        defaults["Present Input Voltage"] = round(self.model.nominal_voltage_v * 10)
        defaults["Goal PWM"] = defaults["PWM Limit"]
        if self.has("Goal Current"):
            defaults["Goal Current"] = defaults["Current Limit"]
        for name, value in {**defaults, **keep}.items():
            if self.has(name):
                self.set(name, value)
        for data, pointer in self._indirect.items():
            # e-Manual default: Indirect Address n holds the address of Indirect Data n.
            self.memory[pointer:pointer + 2] = data.to_bytes(2, "little")
        self._move = None
        self._registered = None
        self._set_position(position)

    def _apply_overrides(self) -> None:
        self.set("ID", self.servo_id)
        for name, value in self.registers.items():
            self._check_override(name, value)
            self.set(name, value)
        if "Goal Position" not in self.registers:
            self.set("Goal Position", self._present_ticks())

    def _check_override(self, name: str, value: int) -> None:
        """Refuse an override the item cannot hold (its size and sign), or one a write
        would be refused with Data Range Error, naming the servo, the item and the range."""
        bits = 8 * self._item(name).size
        low, high = ((-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if name in SIGNED
                     else (0, (1 << bits) - 1))
        if name not in READ_ONLY and name in _RANGES:
            low, high = max(low, _RANGES[name][0]), min(high, _RANGES[name][1])
        where = f"sim servo {self.servo_id}: {name} = {value}"
        if not low <= value <= high:
            raise ConfigError(f"{where} is outside {low}..{high}, the values the servo takes")
        if name not in READ_ONLY and self._range_error(name, value):
            raise ConfigError(f"{where} is not a value the servo takes (a write of it "
                              f"answers Data Range Error)")

    def reboot(self) -> None:
        """Restart: RAM back to defaults (torque off, errors cleared), EEPROM kept."""
        eeprom = bytes(self.memory[:EEPROM_END])
        position = self._present_ticks()
        if self.get("Operating Mode") != OperatingMode.EXTENDED_POSITION:
            position %= self.model.ticks_per_rev
        indirect = {p: bytes(self.memory[p:p + 2]) for p in self._indirect.values()}
        self._factory_defaults(FACTORY_RESET_ALL, position)
        self.memory[:EEPROM_END] = eeprom
        for pointer, value in indirect.items():
            self.memory[pointer:pointer + 2] = value
        self._set_position(position)
        self.set("Goal Position", position)
        self._boot_s = self.clock()

    def factory_reset(self, option: int) -> int:
        """Factory Reset with ``option`` (0xFF, 0x01, 0x02); returns the error number."""
        if option not in (FACTORY_RESET_ALL, FACTORY_RESET_KEEP_ID, FACTORY_RESET_KEEP_ID_BAUD):
            return StatusError.DATA_RANGE_ERROR
        self.update()
        self._factory_defaults(option, self._present_ticks())
        self.set("Goal Position", self._present_ticks())
        return 0

    def clear(self, params: bytes) -> int:
        """Clear instruction: reset the multi-turn count (only when stopped)."""
        if params != CLEAR_MULTI_TURN:
            return StatusError.DATA_RANGE_ERROR
        self.update()
        if self._move is not None:
            return StatusError.RESULT_FAIL
        position = self._present_ticks() % self.model.ticks_per_rev
        self._set_position(position)
        self.set("Goal Position", position)
        return 0

    def latch_hardware_error(self, bits: int) -> None:
        """Latch Hardware Error Status ``bits`` until Reboot; torque goes off if any of
        them is enabled in Shutdown (overload, overheating, electrical shock by default)."""
        self.update()
        self.set("Hardware Error Status", self.get("Hardware Error Status") | bits)
        if bits & self.get("Shutdown"):
            self._torque_off()

    # -- reads and writes ----------------------------------------------------

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """Read ``length`` bytes from ``address``: ``(error number, data)``."""
        if length < 1 or address < 0 or address + length > len(self.memory):
            return StatusError.ACCESS_ERROR, b""
        self.update()
        return 0, bytes(self.memory[self._resolve(a)] for a in range(address, address + length))

    def _resolve(self, address: int) -> int:
        """The byte an address really reads/writes (Indirect Data -> its target)."""
        pointer = self._indirect.get(address)
        if pointer is None:
            return address
        target = int.from_bytes(self.memory[pointer:pointer + 2], "little")
        return target if target < len(self.memory) else address

    def check_write(self, address: int, data: bytes) -> int:
        """The error number writing ``data`` at ``address`` would give (0: accepted)."""
        if not data or address < 0 or address + len(data) > len(self.memory):
            return StatusError.ACCESS_ERROR
        targets = [self._resolve(a) for a in range(address, address + len(data))]
        for start, chunk in _runs(targets, data):
            error = self._check_run(start, chunk)
            if error:
                return error
        return 0

    def _check_run(self, address: int, data: bytes) -> int:
        end = address + len(data)
        position = address
        while position < end:
            owner = self._owner.get(position)
            if owner is None:
                return StatusError.ACCESS_ERROR
            item_address, size, name = owner
            if item_address != position or item_address + size > end:
                return StatusError.DATA_LENGTH_ERROR
            if name in READ_ONLY:
                return StatusError.ACCESS_ERROR
            if item_address < EEPROM_END and self.torque_on:
                return StatusError.ACCESS_ERROR
            value = self._value(name, data[position - address:position - address + size])
            error = self._range_error(name, value) or self._limit_error(name, value, address,
                                                                         data)
            if error:
                return error
            position += size
        return 0

    def _range_error(self, name: str, value: int) -> int:
        low_high = _RANGES.get(name)
        if name == "Operating Mode":
            allowed = set(OperatingMode)
            if self.has("Goal Current"):
                allowed |= {0, 5}
            return 0 if value in allowed else StatusError.DATA_RANGE_ERROR
        if name == "Max Voltage Limit" or name == "Min Voltage Limit":
            defaults = {**_DEFAULTS, **_MODEL_DEFAULTS.get(self.model.name, {})}
            low_high = (defaults["Min Voltage Limit"], defaults["Max Voltage Limit"])
        if name.startswith("Indirect Address"):
            low_high = (EEPROM_END, len(self.memory) - 1)
        if low_high and not low_high[0] <= value <= low_high[1]:
            return StatusError.DATA_RANGE_ERROR
        return 0

    def _pending(self, name: str, address: int, data: bytes) -> int:
        """The value ``name`` will have after this write (the written one if it covers it)."""
        item = self._item(name)
        offset = item.address - address
        if offset >= 0 and offset + item.size <= len(data):
            return self._value(name, data[offset:offset + item.size])
        return self.get(name)

    def _limit_error(self, name: str, value: int, address: int, data: bytes) -> int:
        if name == "Goal Position":
            mode = self._pending("Operating Mode", address, data)
            if mode == OperatingMode.EXTENDED_POSITION:
                if abs(value) > EXTENDED_RANGE_TICKS:
                    return StatusError.DATA_RANGE_ERROR
            elif not (self._pending("Min Position Limit", address, data) <= value
                      <= self._pending("Max Position Limit", address, data)):
                return StatusError.DATA_LIMIT_ERROR
        elif name in _LIMITED_BY and abs(value) > self._pending(_LIMITED_BY[name], address,
                                                                 data):
            return StatusError.DATA_LIMIT_ERROR
        return 0

    def write(self, address: int, data: bytes) -> int:
        """Write ``data`` at ``address`` under the servo's rules; returns the error number.

        Nothing is written unless every byte is accepted.
        """
        error = self.check_write(address, data)
        if error:
            return error
        self.update()
        targets = [self._resolve(a) for a in range(address, address + len(data))]
        for start, chunk in _runs(targets, data):
            self._apply(start, chunk)
        return 0

    def _apply(self, address: int, data: bytes) -> None:
        torque_item, goal_item = self._item("Torque Enable"), self._item("Goal Position")
        was_on = self.torque_on
        latched = self.get("Hardware Error Status") & self.get("Shutdown")
        self.memory[address:address + len(data)] = data
        end = address + len(data)
        if address <= torque_item.address < end:
            if latched:
                self.set("Torque Enable", 0)  # a latched shutdown keeps the torque off
            elif self.torque_on and not was_on:
                self.set("Goal Position", self._present_ticks())
            elif was_on and not self.torque_on:
                self._torque_off()
        if address <= goal_item.address < end:
            goal = self.get("Goal Position")
            self.goal_log.append(goal)
            if self.torque_on:
                self._start_move(goal)

    def reg_write(self, address: int, data: bytes) -> int:
        """Reg Write: check now, hold until Action; returns the error number."""
        error = self.check_write(address, data)
        if error:
            return error
        self._registered = (address, bytes(data))
        self.set("Registered Instruction", 1)
        return 0

    def action(self) -> int:
        """Action: apply the registered write (Instruction Error if there is none)."""
        if self._registered is None:
            return StatusError.INSTRUCTION_ERROR
        address, data = self._registered
        self._registered = None
        self.set("Registered Instruction", 0)
        return self.write(address, data)

    # -- motion --------------------------------------------------------------

    @property
    def _ticks_per_s_per_unit(self) -> float:
        return VELOCITY_UNIT_RPM / 60.0 * self.model.ticks_per_rev

    def _present_ticks(self) -> int:
        return self.get("Present Position")

    def _set_position(self, ticks: float) -> None:
        self.set("Present Position", math.floor(ticks + 0.5))
        self.set("Present Velocity", 0)
        self.set("Moving", 0)
        self.set("Moving Status", 0)
        self._exact_ticks = float(ticks)

    def _torque_off(self) -> None:
        self.set("Torque Enable", 0)
        self._move = None
        self.set("Present Velocity", 0)
        self.set("Moving", 0)
        self.set("Moving Status", 0)

    def speed_cap_ticks_s(self) -> float:
        """Fastest the servo turns: Velocity Limit and the no-load speed, ticks/s."""
        cap = self.model.no_load_speed_rpm / 60.0 * self.model.ticks_per_rev
        limit = self.get("Velocity Limit")
        return min(cap, limit * self._ticks_per_s_per_unit) if limit > 0 else cap

    def _start_move(self, goal: int) -> None:
        now = self.clock()
        start, v0 = self._exact_ticks, self._velocity_ticks_s(now)
        distance = goal - start
        cap = self.speed_cap_ticks_s()
        profile_velocity = self.get("Profile Velocity")
        profile_accel = self.get("Profile Acceleration")
        if self.get("Drive Mode") & DriveMode.TIME_BASED_PROFILE and profile_velocity > 0:
            total_s = profile_velocity / 1000.0
            accel_s = min(profile_accel, profile_velocity // 2) / 1000.0
            peak = abs(distance) / (total_s - accel_s)
            if peak > cap:  # too far for that time: stretch it at the speed cap
                total_s, peak = abs(distance) / cap + accel_s, cap
            direction = math.copysign(1.0, distance)
            if accel_s > 0:
                accel = direction * peak / accel_s
                segments = [(accel_s, accel), (total_s - 2 * accel_s, 0.0), (accel_s, -accel)]
                kind = PROFILE_TRAPEZOID if total_s > 2 * accel_s else PROFILE_TRIANGLE
            else:
                segments, kind = [(total_s, 0.0)], PROFILE_RECTANGLE
            v0 = direction * peak if accel_s == 0 else 0.0
        else:
            v_max = min(profile_velocity * self._ticks_per_s_per_unit, cap) \
                if profile_velocity > 0 else cap
            a_max = profile_accel * ACCELERATION_UNIT_RPM2 / 3600.0 * self.model.ticks_per_rev \
                if profile_accel > 0 else math.inf
            if math.isinf(a_max):
                v0 = math.copysign(v_max, distance)
            segments = plan_profile(distance, v0, v_max, a_max)
            if profile_velocity == 0:
                kind = PROFILE_STEP
            elif math.isinf(a_max):
                kind = PROFILE_RECTANGLE
            else:
                kind = PROFILE_TRAPEZOID if any(a == 0 for _, a in segments) else PROFILE_TRIANGLE
        segments = [s for s in segments if s[0] > 0]
        self._move = _Move(now, start, v0, goal, segments, kind) if segments else None
        self.update(now)

    def _velocity_ticks_s(self, now_s: float) -> float:
        if self._move is None:
            return 0.0
        move = self._move
        return evaluate_profile(move.segments, move.v0, now_s - move.start_s)[1]

    def update(self, now_s: float | None = None) -> None:
        """Bring Present Position/Velocity, Moving, Moving Status and Realtime Tick to now."""
        now_s = self.clock() if now_s is None else now_s
        if self.has("Realtime Tick"):
            self.set("Realtime Tick", int((now_s - self._boot_s) * 1000) % 32768)
        move = self._move
        if move is None:
            return
        elapsed = now_s - move.start_s
        status = move.kind << 4
        if elapsed >= move.duration_s:
            self._move = None
            self._exact_ticks = float(move.goal_ticks)
            velocity = 0.0
            status |= IN_POSITION
        else:
            displacement, velocity = evaluate_profile(move.segments, move.v0, elapsed)
            self._exact_ticks = move.start_ticks + displacement
            status |= PROFILE_ONGOING
        self.set("Present Position", math.floor(self._exact_ticks + 0.5))
        velocity_units = round(velocity / self._ticks_per_s_per_unit)
        self.set("Present Velocity", velocity_units)
        moving = self._move is not None or abs(velocity_units) > self.get("Moving Threshold")
        self.set("Moving", int(moving))
        self.set("Moving Status", status)


def _runs(targets: list[int], data: bytes) -> list[tuple[int, bytes]]:
    """Split bytes bound for ``targets`` into runs of consecutive addresses."""
    runs: list[tuple[int, bytearray]] = []
    for target, byte in zip(targets, data, strict=True):
        if runs and runs[-1][0] + len(runs[-1][1]) == target:
            runs[-1][1].append(byte)
        else:
            runs.append((target, bytearray([byte])))
    return [(start, bytes(chunk)) for start, chunk in runs]
