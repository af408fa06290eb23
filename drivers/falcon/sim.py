"""Running the emulated Falcon: over a pty (a C++ thread serves it) or in-process.

The emulator's hand follows scripts; `SimulatedOperator` is the person at the desk who, when
the Falcon asks to be homed (homing bit set, not homed), pulls the grip out and pushes it in.
"""

from __future__ import annotations

import threading
from typing import Any

from telehaptic.core import SimFalcon, SimFalconPtyServer

__all__ = ["SimFalconPty", "SimulatedOperator"]


class SimulatedOperator:
    """Watches a SimFalcon and performs the homing motion whenever homing is asked for."""

    def __init__(self, sim: Any, motion_s: float = 1.0, poll_s: float = 0.02) -> None:
        self._sim = sim
        self._motion_s = motion_s
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="falcon-sim-operator", daemon=True)
        self.motions = 0

    def start(self) -> SimulatedOperator:
        self._thread.start()
        return self

    def _run(self) -> None:
        busy_until = -1.0
        while not self._stop.wait(self._poll_s):
            state = self._sim.state()
            if state["mode"] != "running" or not state["homing_requested"]:
                continue
            if state["homed_axes"] == 0x7 or state["time_s"] < busy_until:
                continue
            self._sim.script_homing_motion(self._motion_s)
            busy_until = state["time_s"] + self._motion_s + 0.2
            self.motions += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


class SimFalconPty:
    """An emulated Falcon on a pty: `with SimFalconPty(cold=True) as sim: open(sim.path)`."""

    def __init__(self, *, cold: bool = False, operator: bool = True, **sim_options: Any) -> None:
        self.sim = SimFalcon(cold_start=cold, **sim_options)
        self.server = SimFalconPtyServer(self.sim)
        self.path: str = self.server.path
        self.operator = SimulatedOperator(self.sim).start() if operator else None

    def close(self) -> None:
        if self.operator is not None:
            self.operator.stop()
        self.server.stop()

    def __enter__(self) -> SimFalconPty:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
