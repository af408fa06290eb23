"""The grasp teleoperation session (seed 001): Falcon master, BarrettHand slave, UDP link.

- `FalconMaster`: the 1 kHz C++ Falcon loop with the grasp-feedback force law (eq. 7 on z) and
  the C++ master end of the link (`GraspMasterLink`) as its tick hook; nothing of it runs in
  Python. The slave's k_p (eq. 4) is applied to the eq. 5 mapping inside the loop, clamped to
  `k_p_range` (object-based mapping) or pinned to `k_p_constant` (constant mapping).
- `HandSlave`: `slave.GraspSlave` on its own thread: pre-estimation, then the grasp under
  velocity control toward the commanded positions.
- `GraspSession`: the Session the service runs. With real devices it runs whichever side the
  config enables (one machine or two, configured by addresses). With `--sim` it runs both on
  the emulators (the C++ `SimFalcon` in-process, the BarrettHand emulator on a pty) over loopback
  UDP, with a scripted operator that pre-estimates and grasps each of the five seed objects.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

from telehaptic.config import parse_address

__all__ = ["FalconMaster", "GraspSession", "HandSlave", "ScriptedGrasp"]

FALCON_BUTTONS = {"none": 0, "plus": 0x1, "forward": 0x2, "centre": 0x4, "minus": 0x8}
# Default grip-button toggles (falcon_loop.hpp): minus -> F1, centre -> F2, plus -> F3.
SELECT_FINGERS = (0x8, 0x4, 0x1)
WORKSPACE_CENTRE_M = (0.0, 0.0, 0.11)
SIM_PRE_SHAPE_RAD = 0.1


def _read_key(path: str) -> bytes | None:
    if not path:
        return None
    with open(path, "rb") as handle:
        return handle.read().strip() or None


class FalconMaster:
    """The master side: Falcon loop + grasp-feedback law + link hook."""

    def __init__(self, settings, *, sim: bool, local: tuple[str, int] | None = None,
                 peer: tuple[str, int] | None = None, over_pty: bool = False) -> None:
        from telehaptic.core import (
            FalconLoop,
            ForceLawConfig,
            ForceLawKind,
            GraspMasterLink,
            SimFalcon,
        )

        self.settings = settings
        local_host, local_port = local or parse_address(settings.local_address)
        peer_host, peer_port = peer or parse_address(settings.peer_address)
        if settings.mapping == "constant":
            k_p_min = k_p_max = settings.k_p_constant
        else:
            k_p_min, k_p_max = settings.k_p_range
        self.link = GraspMasterLink(
            local_host=local_host, local_port=local_port, peer_host=peer_host,
            peer_port=peer_port, key=_read_key(settings.hmac_key_file),
            timeout_s=settings.link_timeout_s, k_p_min=k_p_min, k_p_max=k_p_max,
            dead_man_button=FALCON_BUTTONS[settings.deadman_button],
        )
        period_s = 1.0 / settings.loop_rate_hz
        # The loop waits at most 0.6 ms for the device's reply, and never most of a period.
        options = dict(period_s=period_s, reply_wait_s=min(0.0006, 0.6 * period_s),
                       max_force_n=settings.force_limit_n, k_p=k_p_min, spread_k_p=k_p_min)
        self.sim_falcon = None
        self.sim_pty = None
        self.falcon = None
        if sim and not over_pty:
            self.sim_falcon = SimFalcon()
            self.loop = FalconLoop.with_sim(self.sim_falcon, **options)
        else:
            from telehaptic.drivers.falcon import Falcon

            url = settings.falcon_url
            if sim:  # the driver's whole hardware path, against the emulator on a pty
                from telehaptic.drivers.falcon.sim import SimFalconPty

                self.sim_pty = SimFalconPty(cold=False)
                self.sim_falcon = self.sim_pty.sim
                url = self.sim_pty.path
            self.falcon = Falcon.open(url)
            if not self.falcon.firmware_loaded():
                if not settings.firmware_path:
                    raise RuntimeError(
                        "grasp.master.firmware_path: the Falcon has no firmware loaded and no "
                        "firmware image is configured"
                    )
                self.falcon.load_firmware(settings.firmware_path)
            self.falcon.home(timeout_s=60.0)
            # The loop is built here rather than by Falcon.start_loop so that the link hook is
            # attached before it starts.
            self.loop = FalconLoop.with_fd(self.falcon.port.fileno(), **options)
        self.loop.add_hook(self.link)
        law = ForceLawConfig()
        law.kind = ForceLawKind.GRASP_FEEDBACK
        law.grasp_gain = settings.force_scale
        law.grasp_timeout_s = settings.link_timeout_s
        self._grasp_law = law
        self._zero_law = ForceLawConfig()
        self.loop.set_force_law(law)

    def start(self) -> dict:
        return self.loop.start()

    def safe_state(self) -> None:
        """Zero Falcon force at once (the law is swapped lock-free); the loop keeps running."""
        self.loop.set_force_law(self._zero_law)

    def resume(self) -> None:
        self.loop.set_force_law(self._grasp_law)

    def stop(self) -> None:
        self.loop.stop()
        if self.falcon is not None:
            with contextlib.suppress(OSError):  # a pulled cable has nothing left to close
                self.falcon.close()
        if self.sim_pty is not None:
            self.sim_pty.close()

    def status(self) -> dict[str, Any]:
        snapshot = self.loop.snapshot()
        stats = self.loop.stats()
        link_state = self.link.state()
        link_stats = self.link.stats()
        return {
            "loop": stats,
            "homed": snapshot["homed"],
            "comm_fault": snapshot["comm_fault"],
            "selection": snapshot["selection"],
            "force_n": snapshot["force_n"],
            "k_p": snapshot["k_p"],
            "link_ok": link_state["link_ok"],
            "link": link_stats,
            "slave_phase": int(link_state["feedback"].phase),
        }


class HandSlave:
    """The slave side: BarrettHand + GraspSlave on a thread."""

    def __init__(self, settings, *, sim: bool, master_settings=None,
                 object_name: str | None = "sponge", local: tuple[str, int] | None = None) -> None:
        from telehaptic.core import LinkEndpoint
        from telehaptic.drivers import barretthand
        from telehaptic.grasp.pre_estimation import PreEstimationSettings
        from telehaptic.grasp.slave import GraspSlave

        self.settings = settings
        pre = settings.pre_estimation
        k_p_range = (1e-9, 1e9)
        if master_settings is not None:  # one machine: clamp here as well as on the master
            k_p_range = tuple(master_settings.k_p_range)
        estimation = PreEstimationSettings(
            contact_force_n=pre.contact_force_n, light_force_n=pre.peak_force_n,
            estimate_exponent=pre.estimate_exponent, initial_exponent=pre.fixed_n,
            forgetting=pre.forgetting_factor, k_e=settings.k_e, k_p_range=k_p_range,
        )
        local_host, local_port = local or parse_address(settings.local_address)
        peer_host, peer_port = parse_address(settings.peer_address)
        timeout_s = master_settings.link_timeout_s if master_settings is not None else 0.1
        self.endpoint = LinkEndpoint("slave", local_host=local_host, local_port=local_port,
                                     peer_host=peer_host, peer_port=peer_port,
                                     key=_read_key(settings.hmac_key_file), timeout_s=timeout_s)
        self.emulator = None
        clock = None
        pace_s = None
        if sim:
            # The emulator advances its physics 10 ms per RealTime cycle: the pre-contact runs
            # on that simulated clock (faster than real time), the grasp is paced to the wall
            # clock so the hand moves with the operator.
            step_s = 0.01
            self.emulator = barretthand.Emulator(object_name=object_name, model=settings.model,
                                                 cycle_step_s=step_s)
            url = self.emulator.serve_pty()
            clock = lambda feedback, cycle: cycle * step_s  # noqa: E731
            pace_s = step_s
        else:
            url = settings.hand_url
        # The emulator does not pace its line (fast mode): no baud switch, which costs a real
        # hand's settling wait.
        self.hand = barretthand.connect(url, model=settings.model)
        if settings.strain_k_f_n_per_count:  # from `telehaptic calibrate hand`
            nominal = barretthand.StrainCalibration.nominal(self.hand.model)
            zero = settings.strain_zero_counts or tuple(nominal.zero_counts.values())
            self.hand.calibration = barretthand.StrainCalibration(
                dict(zip((1, 2, 3), zero, strict=True)),
                dict(zip((1, 2, 3), settings.strain_k_f_n_per_count, strict=True)))
        self.hand.initialize()
        self.hand.open_fingers()
        if sim:
            # Start the fingers pre-shaped 0.1 rad closed (inside every seed object's contact
            # angle, 0.125 rad and up): the pre-contact then spends its time on the object.
            self.hand.move_to_angle((1, 2, 3), SIM_PRE_SHAPE_RAD)
        self.slave = GraspSlave(self.hand, self.endpoint, settings=estimation, clock=clock,
                                pace_s=pace_s)
        self.thread: threading.Thread | None = None

    def start(self) -> None:
        self.thread = threading.Thread(target=self._run, name="grasp-slave", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        # A fault is kept on self.slave.fault; the session reports it (status()["fault"]).
        with contextlib.suppress(BaseException):
            self.slave.run()

    def safe_state(self) -> None:
        self.slave.hold(True)

    def resume(self) -> None:
        self.slave.hold(False)

    def stop(self) -> None:
        self.slave.request_stop()
        if self.thread is not None:
            self.thread.join(timeout=5.0)
        try:
            self.hand.close()
        finally:
            if self.emulator is not None:
                self.emulator.close()

    def status(self) -> dict[str, Any]:
        record = self.slave.current
        out: dict[str, Any] = {
            "phase": self.slave.phase.name.lower(),
            "k_p": self.slave.k_p,
            "cycles": self.slave.cycles,
            "link": self.endpoint.stats(),
            "fault": repr(self.slave.fault) if self.slave.fault else None,
        }
        if record is not None and record.estimate is not None:
            out["object"] = record.object_name
            out["stiffness_n_per_m"] = record.estimate.mean_stiffness_n_per_m
        return out


@dataclass(frozen=True)
class ScriptedGrasp:
    """The simulated operator's grasp of one object, in seconds and metres."""

    select_s: float = 0.12  # press F1, F2, F3 (each a toggle)
    push_s: float = 0.5  # push the grip forward (-z): the fingers close
    push_m: float = 0.025
    hold_s: float = 0.05
    release_s: float = 0.15  # back to the start: the fingers open


class GraspSession:
    """The Session `telehaptic run` runs as "grasp"."""

    name = "grasp"

    def __init__(self, settings, *, sim: bool, log=None, recorder=None,
                 objects: tuple[str, ...] | None = None,
                 script: ScriptedGrasp | None = None,
                 ephemeral_ports: bool | None = None,
                 falcon_over_pty: bool = False) -> None:
        self.settings = settings
        self.sim = sim
        self.log = log
        self.recorder = recorder
        self.script = script or ScriptedGrasp()
        # --sim binds both ends to free loopback ports (so that a sim never collides with a
        # daemon or another sim); tests that put a relay in between pass False.
        self.ephemeral_ports = sim if ephemeral_ports is None else ephemeral_ports
        # --sim with the Falcon on a pty: the driver's hardware path (open, firmware check,
        # homing, the loop on the fd) against the emulator, instead of the in-process channel.
        self.falcon_over_pty = falcon_over_pty
        if objects is None:
            from telehaptic.drivers.barretthand import OBJECTS

            objects = tuple(OBJECTS)
        self.objects = objects
        self.master: FalconMaster | None = None
        self.slave: HandSlave | None = None
        self._operator: threading.Thread | None = None
        self._stop = threading.Event()
        self._done = threading.Event()
        self._results: list[dict[str, Any]] = []
        self._error: BaseException | None = None
        self._recording: threading.Thread | None = None
        if recorder is not None:
            from telehaptic.recording import SCHEMAS

            for topic, schema in (("/falcon", "telehaptic.Falcon"), ("/hand", "telehaptic.Hand"),
                                  ("/estimate", "telehaptic.Estimate"),
                                  ("/loop_timing", "telehaptic.LoopTiming")):
                recorder.add_channel(topic, SCHEMAS[schema])

    # ---- Session protocol ---------------------------------------------------------------

    def start(self) -> None:
        master_settings = self.settings.master
        slave_settings = self.settings.slave
        self._stop.clear()
        self._done.clear()
        self._results.clear()
        self._error = None
        local = ("127.0.0.1", 0) if self.ephemeral_ports else None
        if self.sim or slave_settings.enabled:
            self.slave = HandSlave(slave_settings, sim=self.sim,
                                   master_settings=master_settings,
                                   object_name=self.objects[0] if self.objects else None,
                                   local=local)
        if self.sim or master_settings.enabled:
            peer = (("127.0.0.1", self.slave.endpoint.local_port)
                    if self.ephemeral_ports and self.slave is not None else None)
            self.master = FalconMaster(master_settings, sim=self.sim, local=local, peer=peer,
                                       over_pty=self.falcon_over_pty)
            if self.ephemeral_ports and self.slave is not None:
                self.slave.endpoint.set_peer("127.0.0.1", self.master.link.local_port)
            self.master.start()
        if self.slave is not None:
            self.slave.start()
        if self.sim:
            self._operator = threading.Thread(target=self._operate, name="grasp-operator",
                                              daemon=True)
            self._operator.start()
        if self.recorder is not None:
            self._recording = threading.Thread(target=self._record, name="grasp-recording",
                                               daemon=True)
            self._recording.start()

    def stop(self) -> None:
        self._stop.set()
        for thread in (self._operator, self._recording):
            if thread is not None:
                thread.join(timeout=10.0)
        if self.slave is not None:
            self.slave.stop()
        if self.master is not None:
            self.master.stop()

    def safe_state(self) -> None:
        # Force first (the operator's hand), then the robot hand.
        if self.master is not None:
            self.master.safe_state()
        if self.slave is not None:
            self.slave.safe_state()

    def healthy(self) -> bool:
        if self._error is not None:
            return False
        if self.slave is not None and self.slave.slave.fault is not None:
            return False
        return not (self.master is not None and self._overrun_storm(self.master.loop.stats()))

    @staticmethod
    def _overrun_storm(stats: dict[str, Any]) -> bool:
        """More than 20 % of the ticks late, once the loop has run for 2 s."""
        return stats["ticks"] > 2000 and stats["overruns"] > 0.2 * stats["ticks"]

    def status(self) -> dict[str, Any]:
        out: dict[str, Any] = {"done": self._done.is_set()}
        if self.master is not None:
            out["master"] = self.master.status()
        if self.slave is not None:
            out["slave"] = self.slave.status()
        out["objects"] = list(self._results)
        if self._error is not None:
            out["fault"] = {"kind": "exception", "detail": repr(self._error),
                            "recoverable": False}
        elif self.slave is not None and self.slave.slave.fault is not None:
            out["fault"] = {"kind": "device_lost",
                            "detail": f"BarrettHand: {self.slave.slave.fault!r}",
                            "recoverable": True}
        elif self.master is not None and out["master"]["comm_fault"]:
            # The loop already renders zero force; the supervisor restarts us on a fresh device.
            out["fault"] = {"kind": "device_lost", "detail": "the Falcon stopped answering",
                            "recoverable": True}
        elif self.master is not None and self._overrun_storm(out["master"]["loop"]):
            loop = out["master"]["loop"]
            out["fault"] = {"kind": "overrun_storm",
                            "detail": f"Falcon loop: {loop['overruns']} overruns in "
                                      f"{loop['ticks']} ticks", "recoverable": True}
        out["summary"] = self._summary_line(out)
        if self._done.is_set():
            out["result"] = self.result()
        return out

    def result(self) -> dict[str, Any]:
        """The `run --json` object of the grasp session (issue 8's interface)."""
        link = {"rtt_p50_ms": 0.0, "rtt_p99_ms": 0.0, "lost": 0}
        master_loop = {"period_p99_us": 0.0, "overruns": 0}
        if self.master is not None:
            stats = self.master.link.stats()
            link = {"rtt_p50_ms": stats["rtt"]["p50_s"] * 1e3,
                    "rtt_p99_ms": stats["rtt"]["p99_s"] * 1e3, "lost": stats["lost"],
                    "dropped": stats["dropped"]}
            loop = self.master.loop.stats()
            master_loop = {"period_p50_us": loop["period"]["p50_s"] * 1e6,
                           "period_p99_us": loop["period"]["p99_s"] * 1e6,
                           "lateness_p99_us": loop["lateness"]["p99_s"] * 1e6,
                           "overruns": loop["overruns"], "ticks": loop["ticks"],
                           "skipped_ticks": loop["skipped_ticks"]}
        return {"objects": list(self._results), "link": link, "master_loop": master_loop}

    # ---- recording ------------------------------------------------------------------------

    def _record(self, rate_hz: float = 100.0) -> None:
        """Falcon and hand state at `rate_hz`, loop timing each second, estimates when made."""
        recorder = self.recorder
        period_s = 1.0 / rate_hz
        estimates_written = 0
        next_timing = time.monotonic()
        while not self._stop.wait(period_s):
            if self.master is not None:
                snapshot = self.master.loop.snapshot()
                recorder.write("/falcon", {
                    "position_m": snapshot["position_m"], "force_n": snapshot["force_n"],
                    "buttons": snapshot["buttons"], "k_p": snapshot["k_p"]})
                if time.monotonic() >= next_timing:
                    next_timing += 1.0
                    stats = self.master.loop.stats()
                    recorder.write("/loop_timing", {
                        "loop": "falcon", "rate_hz": 1.0 / max(stats["period"]["p50_s"], 1e-9),
                        "period_s": 1.0 / self.settings.master.loop_rate_hz,
                        "lateness_max_s": stats["lateness"]["max_s"],
                        "work_max_s": stats["work"]["max_s"], "overruns": stats["overruns"]})
            if self.slave is not None:
                slave = self.slave.slave
                feedback = slave.last_feedback
                if feedback is not None:
                    angles = feedback.joint_angles_rad
                    recorder.write("/hand", {
                        "finger_angles_rad": [angles.get(m) or 0.0 for m in (1, 2, 3, 4)],
                        "fingertip_force_n": [feedback.fingertip_forces_n.get(f, 0.0)
                                              for f in (1, 2, 3)],
                        "averaged_force_n": feedback.averaged_force_n})
                done = [r for r in slave.records if r.estimate is not None]
                for record in done[estimates_written:]:
                    self._record_estimate(record)
                estimates_written = len(done)

    def _record_estimate(self, record) -> None:
        estimate = record.estimate
        for finger in sorted(estimate.k):
            self.recorder.write("/estimate", {
                "finger": finger, "k": estimate.k[finger], "lam": estimate.lam[finger],
                "n": estimate.n[finger], "stiffness_n_per_m": estimate.stiffness_n_per_m[finger],
                "k_p": estimate.k_p, "samples": estimate.samples[finger],
                "object": record.object_name})
        self.recorder.event("object_estimated", object=record.object_name, k_p=estimate.k_p,
                            stiffness_n_per_m=estimate.mean_stiffness_n_per_m)

    # ---- the simulated operator -----------------------------------------------------------

    def _operate(self) -> None:
        try:
            for name in self.objects:
                if self._stop.is_set():
                    return
                self._results.append(self._one_object(name))
            self._done.set()
        except BaseException as error:
            self._error = error

    def _one_object(self, name: str) -> dict[str, Any]:
        from telehaptic.drivers.barretthand import OBJECTS
        from telehaptic.grasp.pre_estimation import stiffness_at_force_n_per_m

        assert self.master is not None and self.slave is not None
        assert self.slave.emulator is not None and self.master.sim_falcon is not None
        slave = self.slave.slave
        self.slave.emulator.set_object(name)
        slave.begin_object(name)
        deadline = time.monotonic() + 30.0
        while slave.current is None or slave.current.object_name != name \
                or slave.current.estimate is None:
            if self._stop.wait(0.01) or time.monotonic() > deadline:
                raise TimeoutError(f"pre-estimation of {name} did not finish within 30 s")
        # The master must have received the new k_p before the operator moves.
        while abs(self.master.link.state()["applied_k_p"] - self._expected_k_p(slave.k_p)) > 1e-9:
            if self._stop.wait(0.005) or time.monotonic() > deadline:
                raise TimeoutError(f"the master did not apply k_p for {name}")
        self._grasp_motion()
        record = slave.current
        estimate = record.estimate
        preset = OBJECTS[name]
        fingers = sorted(estimate.k)
        k_estimated = sum(estimate.k.values()) / len(fingers) if fingers else 0.0
        n_estimated = sum(estimate.n.values()) / len(fingers) if fingers else 0.0
        return {
            "name": name,
            "k_true": preset.k, "k_estimated": k_estimated,
            "n_true": preset.n, "n_estimated": n_estimated,
            "lam_true": preset.lam,
            "lam_estimated": sum(estimate.lam.values()) / len(fingers) if fingers else 0.0,
            "stiffness_true_n_per_m": stiffness_at_force_n_per_m(
                preset.k, preset.n, self.slave.slave.settings.reference_force_n),
            "stiffness_estimated_n_per_m": estimate.mean_stiffness_n_per_m,
            "k_p": self.master.link.state()["applied_k_p"],
            "pre_estimation_cycles": estimate.cycles,
            "peak_closing_speed_rad_s": record.peak_closing_speed_rad_s,
            "peak_force_n": record.peak_force_n,
            "stops": record.stops,
        }

    def _expected_k_p(self, slave_k_p: float) -> float:
        settings = self.settings.master
        if settings.mapping == "constant":
            return settings.k_p_constant
        low, high = settings.k_p_range
        return min(max(slave_k_p, low), high)

    def _grasp_motion(self) -> None:
        """Select F1-F3, push forward, hold, come back, deselect: one keyframe script."""
        script = self.script
        x, y, z = WORKSPACE_CENTRE_M
        keys = [(0.0, (x, y, z), 0)]
        t = 0.02
        for button in SELECT_FINGERS:
            keys += [(t, (x, y, z), button), (t + 0.02, (x, y, z), 0)]
            t += 0.04
        t = max(t, script.select_s)
        keys.append((t, (x, y, z), 0))
        t += script.push_s
        keys.append((t, (x, y, z - script.push_m), 0))
        t += script.hold_s
        keys.append((t, (x, y, z - script.push_m), 0))
        t += script.release_s
        keys.append((t, (x, y, z), 0))
        for button in SELECT_FINGERS:
            keys += [(t + 0.02, (x, y, z), button), (t + 0.04, (x, y, z), 0)]
            t += 0.04
        assert self.master is not None and self.master.sim_falcon is not None
        self.master.sim_falcon.set_hand_script(keys)
        self._stop.wait(t + 0.05)

    def _summary_line(self, status: dict[str, Any]) -> str:
        parts = []
        master = status.get("master")
        if master is not None:
            period = master["loop"]["period"]
            parts.append(f"falcon p99 {period['p99_s'] * 1e6:.0f}us "
                         f"overruns {master['loop']['overruns']}")
            rtt = master["link"]["rtt"]
            parts.append(f"link {'ok' if master['link_ok'] else 'LOST'} "
                         f"rtt p50 {rtt['p50_s'] * 1e3:.2f}ms")
            parts.append(f"F {master['force_n'][2]:+.2f}N k_p {master['k_p']:.1f}")
        slave = status.get("slave")
        if slave is not None:
            stiffness = slave.get("stiffness_n_per_m")
            parts.append(f"hand {slave['phase']}"
                         + (f" {slave.get('object')} k {stiffness:.0f}N/m"
                            if stiffness is not None and math.isfinite(stiffness) else ""))
        parts.append(f"objects {len(self._results)}/{len(self.objects)}")
        return " | ".join(parts)
