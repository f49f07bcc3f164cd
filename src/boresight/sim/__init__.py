"""The virtual Dynamixel bus: X-series servos answering Protocol 2.0 on a pty.

``protocol`` frames packets, ``servo`` is one servo (memory, rules, motion),
``engine`` the servos of a bus answering packets, ``bus`` the pty process with
timing, faults and the spy log, ``truth`` where the unit really points
(``[sim.truth]``) and its virtual camera. See :class:`VirtualBus`.
"""

from boresight.sim.bus import VirtualBus

__all__ = ["VirtualBus"]
