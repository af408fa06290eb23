"""A BarrettHand on a pty: the serial behaviour of the real hand over the physics of physics.py.

Independent of the driver: this module parses commands and packs RealTime blocks with its own
code (it never imports protocol.py), so a codec bug on one side shows up as a test failure.

Behaviour, from the Barrett manuals (shared/reference/barretthand.md): every character but CR is
echoed as it arrives; lines end LF CR; the prompt "=> " comes only when a command, its motion
included, is finished, and bytes other than ^C are ignored meanwhile; ^C aborts (ERR 16384) or
leaves RealTime; errors are "ERR n" bit masks. RealTime: LOOP answers "*", then control blocks
(C c A a) each get a feedback block or "*".

Timing: with `realtime_clock` motions take their real duration and a RealTime cycle advances the
physics by the wall time since the previous one; without it (the default, for fast tests) a
motion is integrated at once and each cycle advances by `cycle_step_s`. `pace_line` charges the
line's byte time (10 bits per byte at the current baud) for what is received and sent, so
benchmarks see what a real serial line allows.
"""

from __future__ import annotations

import math
import re
import termios
import threading
import time
from dataclasses import dataclass

from ..transport import PtyPort
from .models import FINGERS, SPREAD, HandModel, get_model
from .objects import ObjectPreset, get_object
from .physics import STALL_FORCE_N, HandPhysics

__all__ = ["Emulator", "EmulatorTruth"]

_LF_CR = b"\n\r"
_PROMPT = b"=> "
_CTRL_C = 0x03
_MOTORS = (1, 2, 3, 4)
# RealTime feedback widths (strain, position, temperature), decided here independently of the
# driver: the BH8-262's from the manual, the BH8-280's as documented for this project.
_WIRE_WIDTHS = {"BH8-262": (1, 2, 1), "BH8-280": (2, 4, 1)}
_BAUD_CODES = {6: 600, 12: 1200, 24: 2400, 48: 4800, 96: 9600, 192: 19200, 384: 38400}
_TORQUE_FORCE_N_PER_UNIT = 0.015  # LCT 1000 -> 15 N fingertip force limit
_TERMIOS_SPEEDS = {getattr(termios, f"B{rate}"): rate for rate in _BAUD_CODES.values()}
_BOOT_TIME_S = 1.0  # longest RESET waits for the host to follow it back to the default rate

# error bits
E_NOT_INITIALISED = 4
E_NOT_REACHED = 16
E_UNKNOWN_COMMAND = 32
E_UNKNOWN_PARAMETER = 64
E_INVALID_VALUE = 128
E_READ_ONLY = 256
E_TOO_MANY_ARGS = 1024
E_BAD_HEADER = 2048
E_NO_PREFIX = 4096
E_OVER_TEMPERATURE = 8192
E_ABORTED = 16384

_PREFIXED = {"HI", "C", "O", "M", "HOME", "IC", "IO", "TC", "TO", "T", "FSET", "FGET", "FLOAD",
             "FSAVE", "FDEF", "LOOP"}
_UNPREFIXED = {"PSET", "PGET", "PLOAD", "PSAVE", "PDEF", "VERS", "RESET"}
_MOTION = {"HI", "C", "O", "M", "HOME", "IC", "IO", "TC", "TO"}
_READ_ONLY_MOTOR = {"P", "S", "SG"}
_FLAGS = {"LCV", "LCPG", "LCT", "LFV", "LFS", "LFAP", "LFDP", "LFBP", "LFAIN", "LFDPD"}
_COEFFICIENTS = {"LCVC", "LFVC", "LFDPC"}


@dataclass(frozen=True)
class EmulatorTruth:
    """What the emulated hand really does, for tests and estimators to compare against."""

    time_s: float
    mode: str  # "supervisory" or "realtime"
    object_name: str | None
    positions_counts: dict[int, float]
    joint_angles_rad: dict[int, float]
    velocities_rad_s: dict[int, float]
    penetrations_m: dict[int, float]
    penetration_rates_m_s: dict[int, float]
    contact_forces_n: dict[int, float]
    strain_counts: dict[int, int]
    strain_zero_counts: dict[int, float]
    strain_gain_n_per_count: dict[int, float]
    initialized: dict[int, bool]
    baud: int


class Emulator:
    def __init__(
        self,
        object_name: str | None = "tennis_ball",
        model: str | HandModel = "bh8-280",
        *,
        realtime_clock: bool = False,
        pace_line: bool = False,
        cycle_step_s: float = 0.01,
        motion_step_s: float = 0.005,
        strain_noise_counts: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.model = get_model(model)
        self.realtime_clock = realtime_clock
        self.pace_line = pace_line
        self.cycle_step_s = cycle_step_s
        self.motion_step_s = motion_step_s
        obj = get_object(object_name) if object_name else None
        self.physics = HandPhysics(self.model, obj, strain_noise_counts, seed)
        self._lock = threading.RLock()
        self._port: PtyPort | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._output: bytearray | None = None  # collects output in handle_bytes()
        self._line = bytearray()
        self._rt_buffer = bytearray()
        self.mode = "supervisory"
        self.commands_seen: list[str] = []
        self._injected_error = 0
        self._last_block_time: float | None = None
        self._tx_free_at = 0.0
        self._rx_done_at = 0.0
        self.temperature_tenths = 300
        self._power_up()

    # --- public control --------------------------------------------------------------------

    def serve_pty(self) -> str:
        """Serve on a new pty in a background thread; returns the path a driver opens."""
        if self._thread is not None:
            raise RuntimeError("emulator is already serving")
        self._port = PtyPort()
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="barretthand-emulator",
                                        daemon=True)
        self._thread.start()
        return self._port.path

    @property
    def path(self) -> str | None:
        return self._port.path if self._port else None

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._port is not None:
            self._port.close()
            self._port = None

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_object(self, object_name: str | ObjectPreset | None) -> None:
        """Swap the held object (between grasps); None leaves the hand empty."""
        obj = get_object(object_name) if isinstance(object_name, str) else object_name
        with self._lock:
            self.physics.set_object(obj)

    def truth(self) -> EmulatorTruth:
        with self._lock:
            p = self.physics
            m = self.model
            return EmulatorTruth(
                time_s=p.time_s,
                mode=self.mode,
                object_name=p.obj.name if p.obj else None,
                positions_counts={k: s.position_counts for k, s in p.motors.items()},
                joint_angles_rad={k: p.angle_rad(k) for k in p.motors},
                velocities_rad_s={k: s.velocity_counts_per_s * m.rad_per_count(k)
                                  for k, s in p.motors.items()},
                penetrations_m={f: p.motors[f].penetration_m for f in FINGERS},
                penetration_rates_m_s={f: p.motors[f].penetration_rate_m_s for f in FINGERS},
                contact_forces_n={f: p.motors[f].contact_force_n for f in FINGERS},
                strain_counts={f: p.strain_counts(f) for f in FINGERS},
                strain_zero_counts=dict(p.strain_zero_counts),
                strain_gain_n_per_count=dict(p.strain_gain_n_per_count),
                initialized=dict(self.initialized),
                baud=self.baud,
            )

    def inject_realtime_error(self, code: int = E_OVER_TEMPERATURE) -> None:
        """The next RealTime control block is answered with ERR `code` (fault injection)."""
        with self._lock:
            self._injected_error = code

    def set_temperature_c(self, celsius: float) -> None:
        with self._lock:
            self.temperature_tenths = round(celsius * 10)

    def handle_bytes(self, data: bytes) -> bytes:
        """Feed bytes without a port and return everything the hand answers (tests)."""
        with self._lock:
            self._output = bytearray()
            try:
                self._feed(data)
                return bytes(self._output)
            finally:
                self._output = None

    # --- state ------------------------------------------------------------------------------

    def _power_up(self) -> None:
        self.baud = 9600
        self.mode = "supervisory"
        self.initialized = dict.fromkeys(_MOTORS, False)
        self.props = {m: self._motor_defaults(m) for m in _MOTORS}
        self.saved_props = {m: dict(self.props[m]) for m in _MOTORS}
        self.globals = self._global_defaults()
        self.saved_globals = dict(self.globals)
        self.loop_motors: tuple[int, ...] = ()
        self._reported = {m: 0 for m in _MOTORS}
        self.physics.stop_all()

    def _motor_defaults(self, motor: int) -> dict[str, int]:
        m = self.model
        top = m.counts_max(motor)
        speed = m.default_spread_velocity if motor == SPREAD else m.default_close_velocity
        open_speed = m.default_spread_velocity if motor == SPREAD else m.default_open_velocity
        return {
            "DP": top // 2, "DS": top // 7, "CT": top, "OT": 0, "MCV": speed, "MOV": open_speed,
            "HSG": m.strain_counts_max + 1, "LSG": 0, "TSTOP": 50, "ACCEL": 4,
            "LCV": 1, "LCVC": 1, "LCPG": 1, "LCT": 0, "LFV": 1, "LFVC": 1, "LFS": 1,
            "LFAP": 1, "LFDP": 1, "LFDPC": 1, "LFBP": 0, "LFAIN": 0, "LFDPD": 0,
        }

    @staticmethod
    def _global_defaults() -> dict[str, int]:
        return {"OTEMP": 700, "BAUD": 96, "LFT": 0}

    def _motor_value_ok(self, motor: int, name: str, value: int) -> bool:
        top = self.model.counts_max(motor)
        if name in ("DP", "DS", "CT", "OT"):
            return 0 <= value <= top
        if name in ("MCV", "MOV"):
            return 16 <= value <= 4080
        if name in ("HSG", "MSG", "LSG"):
            return 0 <= value <= self.model.strain_counts_max + 1
        if name in _FLAGS:
            return value in (0, 1)
        if name in _COEFFICIENTS:
            return 1 <= value <= 255
        return 0 <= value <= 65535

    def _read_motor(self, motor: int, name: str) -> int:
        state = self.physics.motors[motor]
        if name == "P":
            return round(state.position_counts)
        if name == "SG":
            return self.physics.strain_counts(motor) if motor != SPREAD else (
                self.model.strain_counts_max)  # no gauge on the spread: full scale
        if name == "S":
            return 0 if self.initialized[motor] else E_NOT_INITIALISED
        if name == "MSG":
            return self.props[motor]["HSG"]
        return self.props[motor][name]

    # --- I/O ----------------------------------------------------------------------------

    def _serve(self) -> None:
        assert self._port is not None
        port = self._port
        while not self._stop.is_set():
            try:
                data = port.read(4096, 0.05)
            except OSError:
                return
            if data:
                self._pace_receive(len(data))
                if not self._rates_match():
                    data = _garble(data)  # framing errors: the hand reads junk
                with self._lock:
                    self._feed(data)

    def _host_baud(self) -> int | None:
        """The rate the driver set on its end of the pty (shared termios), None if unknown."""
        if self._port is None:
            return None
        try:
            speed = termios.tcgetattr(self._port.master_fd)[5]
        except (termios.error, OSError):
            return None
        return _TERMIOS_SPEEDS.get(speed)

    def _rates_match(self) -> bool:
        host = self._host_baud()
        return host is None or host == self.baud

    def _byte_time_s(self) -> float:
        return 10.0 / self.baud

    def _pace_receive(self, count: int) -> None:
        """Note when `count` bytes just read had finished arriving on a real line.

        The pty hands them over at once; nothing the hand says in answer may leave before
        then. One sleep per reply (in `_send`) instead of one per direction keeps the
        pacing close to the line's own timing on a busy machine.
        """
        if self.pace_line:
            now = time.monotonic()
            self._rx_done_at = max(now, self._rx_done_at) + count * self._byte_time_s()

    def _send(self, data: bytes, *, overlapped: bool = False) -> None:
        """Write to the line; `overlapped` bytes (echo) go out while the input still arrives."""
        if self._output is not None:
            self._output += data
            return
        if self._port is None:
            return
        if not self._rates_match():
            data = _garble(data)  # the host, at another rate, reads junk
        if self.pace_line and not overlapped:
            start = max(time.monotonic(), self._tx_free_at, self._rx_done_at)
            self._tx_free_at = start + len(data) * self._byte_time_s()
            delay = self._tx_free_at - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self._port.write(data)

    def _poll_abort(self) -> bool:
        """During motion: True if ^C arrived; anything else is ignored (not accepted)."""
        if self._port is None:
            return False
        data = self._port.read(4096, 0.0)
        return _CTRL_C in data

    # --- supervisory interpreter -------------------------------------------------------------

    def _feed(self, data: bytes) -> None:
        index = 0
        while index < len(data):
            if self.mode == "realtime":
                self._rt_buffer += data[index:]
                rest = self._run_realtime_blocks()
                data, index = rest, 0
                continue
            byte = data[index]
            index += 1
            if byte == _CTRL_C:
                self._line.clear()
                self._send(_LF_CR + _PROMPT)
            elif byte == 0x0D:
                line = self._line.decode("latin-1")
                self._line.clear()
                self._execute(line)
            elif byte == 0x0A:
                continue  # hosts that send CR LF: the LF means nothing
            else:
                self._line.append(byte)
                self._send(bytes([byte]), overlapped=True)  # echo as it arrives

    def _reply(self, lines: list[str] = (), error: int = 0, prompt: bool = True) -> None:
        out = bytearray(_LF_CR)
        for line in lines:
            out += line.encode("ascii") + _LF_CR
        if error:
            out += f"ERR {error}".encode() + _LF_CR
        if prompt:
            out += _PROMPT
        self._send(bytes(out))

    def _execute(self, line: str) -> None:
        text = line.strip().upper()
        self.commands_seen.append(text)
        if not text:
            self._reply()
            return
        words = text.split()
        head, args = words[0], words[1:]
        prefix_match = re.match(r"^([1234GS]*)(.*)$", head)
        assert prefix_match is not None
        prefix, verb = prefix_match.groups()
        if verb not in _PREFIXED | _UNPREFIXED:
            glued = re.match(r"^([A-Z]+)(-?\d+)$", verb)  # "M1000"
            if glued and glued.group(1) in _PREFIXED | _UNPREFIXED:
                verb, args = glued.group(1), [glued.group(2), *args]
            else:
                self._reply(error=E_UNKNOWN_COMMAND)
                return
        if prefix and verb in _UNPREFIXED:
            self._reply(error=E_NO_PREFIX)
            return
        motors = self._prefix_motors(prefix)
        handler = getattr(self, f"_cmd_{verb.lower()}", None)
        if verb in _MOTION:
            self._cmd_motion(verb, motors, args)
        elif handler is not None:
            handler(motors, args)
        else:  # pragma: no cover - every verb has a handler
            self._reply(error=E_UNKNOWN_COMMAND)

    @staticmethod
    def _prefix_motors(prefix: str) -> tuple[int, ...]:
        if not prefix:
            return _MOTORS
        chosen: set[int] = set()
        for char in prefix:
            if char == "G":
                chosen |= {1, 2, 3}
            elif char in "S4":
                chosen.add(4)
            else:
                chosen.add(int(char))
        return tuple(sorted(chosen))

    @staticmethod
    def _ints(args: list[str]) -> list[int] | None:
        try:
            return [int(a) for a in args]
        except ValueError:
            return None

    def _cmd_vers(self, motors, args) -> None:
        self._reply([self.model.firmware_version])

    def _cmd_fget(self, motors, args) -> None:
        if not args:
            self._reply(error=E_UNKNOWN_PARAMETER)
            return
        if len(args) > 1:
            self._reply(error=E_TOO_MANY_ARGS)
            return
        name = args[0]
        if name not in self.props[1] and name not in _READ_ONLY_MOTOR | {"MSG"}:
            self._reply(error=E_UNKNOWN_PARAMETER)
            return
        values = [self._read_motor(m, name) for m in motors]
        if name == "P":  # the manual: FGET P sets the base of LFDP
            for m in motors:
                self._reported[m] = self._read_motor(m, "P")
        self._reply([" ".join(str(v) for v in values)])

    def _cmd_fset(self, motors, args) -> None:
        if not args or len(args) % 2:
            self._reply(error=E_INVALID_VALUE)
            return
        updates: list[tuple[str, int]] = []
        for name, raw in zip(args[::2], args[1::2], strict=True):
            name = "HSG" if name == "MSG" else name
            if name in _READ_ONLY_MOTOR:
                self._reply(error=E_READ_ONLY)
                return
            if name not in self.props[1]:
                self._reply(error=E_UNKNOWN_PARAMETER)
                return
            values = self._ints([raw])
            if values is None or not all(self._motor_value_ok(m, name, values[0])
                                         for m in motors):
                self._reply(error=E_INVALID_VALUE)
                return
            updates.append((name, values[0]))
        for name, value in updates:
            for m in motors:
                self.props[m][name] = value
        self._reply()

    def _cmd_pget(self, motors, args) -> None:
        if len(args) != 1:
            self._reply(error=E_TOO_MANY_ARGS if args else E_UNKNOWN_PARAMETER)
            return
        name = args[0]
        if name == "TEMP":
            self._reply([str(self.temperature_tenths)])
        elif name in self.globals:
            self._reply([str(self.globals[name])])
        else:
            self._reply(error=E_UNKNOWN_PARAMETER)

    def _cmd_pset(self, motors, args) -> None:
        if len(args) != 2:
            self._reply(error=E_TOO_MANY_ARGS if len(args) > 2 else E_INVALID_VALUE)
            return
        name, raw = args
        values = self._ints([raw])
        if name == "TEMP":
            self._reply(error=E_READ_ONLY)
            return
        if name not in self.globals:
            self._reply(error=E_UNKNOWN_PARAMETER)
            return
        if values is None:
            self._reply(error=E_INVALID_VALUE)
            return
        value = values[0]
        if name == "BAUD":
            if value not in _BAUD_CODES:
                self._reply(error=E_INVALID_VALUE)
                return
            self.globals["BAUD"] = value
            self._reply(prompt=False)  # LF CR at the old rate, then switch; the host sends CR
            self.baud = _BAUD_CODES[value]
            return
        if (name == "LFT" and value not in (0, 1)) or (name == "OTEMP" and not 0 <= value <= 1500):
            self._reply(error=E_INVALID_VALUE)
            return
        self.globals[name] = value
        self._reply()

    def _cmd_fsave(self, motors, args) -> None:
        for m in motors:
            self.saved_props[m] = dict(self.props[m])
        self._reply()

    def _cmd_fload(self, motors, args) -> None:
        for m in motors:
            self.props[m] = dict(self.saved_props[m])
        self._reply()

    def _cmd_fdef(self, motors, args) -> None:
        for m in motors:
            self.props[m] = self._motor_defaults(m)
        self._reply()

    def _cmd_psave(self, motors, args) -> None:
        self.saved_globals = dict(self.globals)
        self._reply()

    def _cmd_pload(self, motors, args) -> None:
        self.globals = dict(self.saved_globals)
        self._reply()

    def _cmd_pdef(self, motors, args) -> None:
        self.globals = self._global_defaults()
        self._reply()

    def _cmd_t(self, motors, args) -> None:
        for m in motors:
            self.physics.motors[m].command_counts_per_s = 0.0
            self.physics.motors[m].velocity_counts_per_s = 0.0
        self._reply()

    def _cmd_reset(self, motors, args) -> None:
        saved_baud = self.saved_globals.get("BAUD", 96)
        self._power_up()
        self.baud = _BAUD_CODES.get(saved_baud, 9600)
        self.globals["BAUD"] = saved_baud
        banner = f"BarrettHand Firmware: {self.model.firmware_version}"
        # Rebooting takes a moment; a host that follows the reset to the new rate in time
        # reads the banner.
        deadline = time.monotonic() + _BOOT_TIME_S
        while self._port is not None and not self._rates_match() and time.monotonic() < deadline:
            time.sleep(0.005)
        self._send(_LF_CR + banner.encode() + _LF_CR + _PROMPT)

    def _cmd_loop(self, motors, args) -> None:
        if args:
            self._reply(error=E_TOO_MANY_ARGS)
            return
        if self.temperature_tenths > self.globals["OTEMP"]:
            self._reply(error=E_OVER_TEMPERATURE)
            return
        not_ready = [m for m in motors if not self.initialized[m]]
        if not_ready:
            self._reply(error=E_NOT_INITIALISED)
            return
        self.loop_motors = motors
        self.mode = "realtime"
        self._rt_buffer.clear()
        self._last_block_time = None
        self._send(b"*")

    # --- supervisory motion --------------------------------------------------------------

    def _cmd_motion(self, verb: str, motors: tuple[int, ...], args: list[str]) -> None:
        values = self._ints(args)
        if values is None:
            self._reply(error=E_INVALID_VALUE)
            return
        if len(values) > 1 or (values and verb not in ("M", "IC", "IO")):
            self._reply(error=E_TOO_MANY_ARGS)
            return
        if verb != "HI" and not all(self.initialized[m] for m in motors):
            self._reply(error=E_NOT_INITIALISED)
            return
        if self.temperature_tenths > self.globals["OTEMP"]:
            self._reply(error=E_OVER_TEMPERATURE)
            return
        targets: dict[int, float] = {}
        for m in motors:
            props = self.props[m]
            position = self.physics.motors[m].position_counts
            top = float(self.model.counts_max(m))
            if verb == "HI" or verb == "HOME":
                target = 0.0
            elif verb == "C":
                target = float(props["CT"])
            elif verb == "O":
                target = float(props["OT"])
            elif verb == "TC":
                target = top
            elif verb == "TO":
                target = 0.0
            elif verb == "M":
                target = float(values[0] if values else props["DP"])
            else:  # IC / IO
                step = values[0] if values else props["DS"]
                target = position + step if verb == "IC" else position - step
            if not 0.0 <= target <= top and verb == "M":
                self._reply(error=E_INVALID_VALUE)
                return
            targets[m] = min(max(target, 0.0), top)
        error = self._run_motion(verb, targets)
        if verb == "HI" and not error & E_ABORTED:
            for m in motors:
                self.initialized[m] = True
        self._reply(error=error)

    def _run_motion(self, verb: str, targets: dict[int, float]) -> int:
        """Integrate until every motor is at its target or stopped; ^C aborts."""
        p = self.physics
        moving = dict(targets)
        failed = False
        for m in moving:
            p.motors[m].force_limit_n = STALL_FORCE_N
        stalled_time = dict.fromkeys(moving, 0.0)
        step = self.motion_step_s
        longest_s = 1.0 + 3.0 * max(
            (self.model.counts_max(m) / self._speed_counts_per_s(m, +1) for m in moving),
            default=0.0,
        )
        elapsed = 0.0
        next_wall = time.monotonic()
        while moving:
            for m, target in list(moving.items()):
                state = p.motors[m]
                error = target - state.position_counts
                if abs(error) < 0.5:
                    state.position_counts = target
                    state.command_counts_per_s = 0.0
                    state.velocity_counts_per_s = 0.0
                    del moving[m]
                    continue
                speed = self._speed_counts_per_s(m, 1 if error > 0 else -1)
                # Slow down to land on the target instead of overshooting it in one step.
                state.command_counts_per_s = math.copysign(min(speed, abs(error) / step), error)
            if not moving:
                break
            p.step(step)
            elapsed += step
            for m in list(moving):
                state = p.motors[m]
                strain = p.strain_counts(m) if m != SPREAD else None
                high, low = self.props[m]["HSG"], self.props[m]["LSG"]
                over = strain is not None and high <= self.model.strain_counts_max and (
                    strain > high)
                under = strain is not None and low > 0 and strain < low
                stalled_time[m] = stalled_time[m] + step if state.stalled else 0.0
                if over or under or stalled_time[m] >= 0.05:
                    state.command_counts_per_s = 0.0
                    state.velocity_counts_per_s = 0.0
                    del moving[m]
                    if verb in ("M", "HOME", "IC", "IO", "HI"):
                        failed = True
            if elapsed > longest_s:
                failed = True
                break
            if self.realtime_clock:
                next_wall += step
                self._lock.release()  # let truth() readers in while the motion runs
                try:
                    delay = next_wall - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                finally:
                    self._lock.acquire()
            if self._poll_abort():
                p.stop_all()
                return E_ABORTED
        p.stop_all()
        return E_NOT_REACHED if failed else 0

    def _speed_counts_per_s(self, motor: int, direction: int) -> float:
        units = self.props[motor]["MCV" if direction > 0 else "MOV"]
        return units / 16.0 * 1000.0  # 1/16 count per ms

    # --- RealTime -----------------------------------------------------------------------

    def _control_size(self) -> int:
        size = 0
        for m in self.loop_motors:
            props = self.props[m]
            size += props["LCV"] + props["LCPG"] + 2 * props["LCT"]
        return size

    def _run_realtime_blocks(self) -> bytes:
        """Consume complete control blocks; return bytes left for supervisory mode, if any."""
        buffer = self._rt_buffer
        while buffer and self.mode == "realtime":
            header = buffer[0]
            if header == _CTRL_C:
                del buffer[:1]
                self._leave_realtime()
                self._send(_LF_CR + _PROMPT)
                break
            if header in b"Cc":
                need = 1 + self._control_size()
            elif header in b"Aa":
                need = 1
            else:
                del buffer[:1]
                self._leave_realtime()
                self._reply(error=E_BAD_HEADER)
                break
            if len(buffer) < need:
                return b""
            block = bytes(buffer[:need])
            del buffer[:need]
            self._realtime_block(block)
        rest = bytes(buffer) if self.mode != "realtime" else b""
        if self.mode != "realtime":
            buffer.clear()
        return rest

    def _leave_realtime(self) -> None:
        self.mode = "supervisory"
        self.physics.stop_all()
        for m in _MOTORS:
            self.physics.motors[m].force_limit_n = STALL_FORCE_N

    def _realtime_block(self, block: bytes) -> None:
        header = chr(block[0])
        now = time.monotonic()
        if self.realtime_clock:
            last = self._last_block_time
            dt = 0.0 if last is None else min(max(now - last, 0.0), 0.1)
        else:
            dt = self.cycle_step_s
        self._last_block_time = now
        error = self._injected_error
        if self.temperature_tenths > self.globals["OTEMP"]:
            error |= E_OVER_TEMPERATURE
        if error:
            self._injected_error = 0
            self._leave_realtime()
            self._reply(error=error)
            return
        gains: dict[int, int] = {}
        offset = 1
        if header in "Cc":
            for m in self.loop_motors:
                props = self.props[m]
                state = self.physics.motors[m]
                if props["LCV"]:
                    raw = int.from_bytes(block[offset : offset + 1], "big", signed=True)
                    offset += 1
                    # 4.4 fixed point (counts per ms) times LCVC
                    state.command_counts_per_s = raw / 16.0 * props["LCVC"] * 1000.0
                    state.force_limit_n = STALL_FORCE_N
                if props["LCPG"]:
                    gains[m] = block[offset]
                    offset += 1
                if props["LCT"]:
                    torque = int.from_bytes(block[offset : offset + 2], "big", signed=True)
                    offset += 2
                    if not props["LCV"]:
                        direction = 1 if torque > 0 else -1
                        state.command_counts_per_s = (
                            0.0 if torque == 0 else direction * self._speed_counts_per_s(
                                m, direction))
                        state.force_limit_n = abs(torque) * _TORQUE_FORCE_N_PER_UNIT
        self.physics.step(dt, gains)
        if header in "ca":
            self._send(b"*")
        else:
            self._send(self._feedback_block())

    def _feedback_block(self) -> bytes:
        strain_bytes, position_bytes, temperature_bytes = _WIRE_WIDTHS[self.model.name]
        out = bytearray(b"*")
        for m in self.loop_motors:
            props = self.props[m]
            state = self.physics.motors[m]
            position = min(max(round(state.position_counts), 0), self.model.counts_max(m))
            if props["LFV"]:
                per_ms = state.velocity_counts_per_s / 1000.0 / props["LFVC"]
                out += _clip_s8(int(per_ms)).to_bytes(1, "big", signed=True)
            if props["LFS"]:
                out += self._read_motor(m, "SG").to_bytes(strain_bytes, "big")
            if props["LFAP"]:
                out += position.to_bytes(position_bytes, "big")
            if props["LFDP"]:
                delta = _clip_s8(int((position - self._reported[m]) / props["LFDPC"]))
                self._reported[m] += delta * props["LFDPC"]
                out += delta.to_bytes(1, "big", signed=True)
            if props["LFBP"]:
                out += (0).to_bytes(position_bytes, "big")  # breakaway is not modelled
            if props["LFAIN"]:
                out += b"\x00"  # no analog input wired
        if self.globals["LFT"]:
            celsius = min(max(round(self.temperature_tenths / 10), 0), 255)
            out += celsius.to_bytes(temperature_bytes, "big")
        return bytes(out)


def _clip_s8(value: int) -> int:
    return max(-128, min(127, value))


def _garble(data: bytes) -> bytes:
    """What a byte at the wrong baud rate turns into: never CR, ^C or plain ASCII."""
    return bytes((b ^ 0x5A) | 0x80 for b in data)
