"""The grasp session end to end on the emulators over loopback UDP (seed 001, issue 8).

Master: the C++ Falcon loop on the emulated Falcon with a scripted hand, the C++ master link as
its tick hook. Slave: the BarrettHand emulator on a pty, holding each seed object. Between
them, for the fault tests, the impairing UDP relay.
"""

from __future__ import annotations

import itertools
import socket
import threading
import time

import pytest
from telehaptic.drivers.barretthand import OBJECTS

from telehaptic.config import settings_from_mapping
from telehaptic.grasp.relay import Impairment, UdpRelay
from telehaptic.grasp.session import GraspSession, ScriptedGrasp


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def grasp_settings(master_peer: str | None = None, slave_peer: str | None = None,
                   **master_options):
    master_port, slave_port = free_udp_port(), free_udp_port()
    master = {"local_address": f"127.0.0.1:{master_port}",
              "peer_address": master_peer or f"127.0.0.1:{slave_port}", **master_options}
    slave = {"local_address": f"127.0.0.1:{slave_port}",
             "peer_address": slave_peer or f"127.0.0.1:{master_port}"}
    return settings_from_mapping({"grasp": {"master": master, "slave": slave}}).grasp


def relayed_settings(relay: UdpRelay, master_port: int, slave_port: int):
    """Master and slave each talking to their side of the relay."""
    a_host, a_port = relay.a_address
    b_host, b_port = relay.b_address
    return settings_from_mapping({"grasp": {
        "master": {"local_address": f"127.0.0.1:{master_port}",
                   "peer_address": f"{a_host}:{a_port}"},
        "slave": {"local_address": f"127.0.0.1:{slave_port}",
                  "peer_address": f"{b_host}:{b_port}"},
    }}).grasp


def run_until_done(session: GraspSession, timeout_s: float = 60.0) -> dict:
    session.start()
    try:
        deadline = time.monotonic() + timeout_s
        while not session.status()["done"]:
            status = session.status()
            assert "fault" not in status, status["fault"]
            assert time.monotonic() < deadline, "the grasp session did not finish"
            time.sleep(0.05)
        return session.result()
    finally:
        session.stop()


@pytest.fixture(scope="module")
def five_objects() -> dict:
    return run_until_done(GraspSession(grasp_settings(), sim=True))


def test_estimated_stiffness_orders_the_five_objects(five_objects):
    objects = five_objects["objects"]
    assert [o["name"] for o in objects] == list(OBJECTS)
    by_truth = sorted(objects, key=lambda o: o["stiffness_true_n_per_m"])
    by_estimate = sorted(objects, key=lambda o: o["stiffness_estimated_n_per_m"])
    assert [o["name"] for o in by_estimate] == [o["name"] for o in by_truth]
    for o in objects:
        # Stated bound: stiffness at 2 N within 20 % (the tin box gets there in 80 um),
        # n within 0.1.
        assert o["stiffness_estimated_n_per_m"] == pytest.approx(o["stiffness_true_n_per_m"],
                                                                 rel=0.20), o["name"]
        assert o["n_estimated"] == pytest.approx(o["n_true"], abs=0.1), o["name"]


def test_k_p_follows_the_estimated_stiffness(five_objects):
    k_p = {o["name"]: o["k_p"] for o in five_objects["objects"]}
    assert k_p["sponge"] < k_p["foam"] < k_p["tennis_ball"] <= k_p["rubber"] <= k_p["tin_box"]
    assert k_p["tin_box"] > 10 * k_p["sponge"]


def test_soft_object_closes_slower_than_stiff(five_objects):
    speed = {o["name"]: o["peak_closing_speed_rad_s"] for o in five_objects["objects"]}
    assert speed["sponge"] < 0.7 * speed["tin_box"]
    assert speed["foam"] < 0.7 * speed["rubber"]


def test_link_figures_are_reported(five_objects):
    link, loop = five_objects["link"], five_objects["master_loop"]
    assert 0 < link["rtt_p50_ms"] <= link["rtt_p99_ms"] < 50
    assert link["lost"] == 0
    assert loop["ticks"] > 1000 and loop["period_p99_us"] > 0


def test_constant_mapping_uses_one_gain_for_every_object():
    settings = grasp_settings(mapping="constant", k_p_constant=12.0)
    result = run_until_done(GraspSession(settings, sim=True, objects=("sponge", "rubber")))
    assert [o["k_p"] for o in result["objects"]] == [12.0, 12.0]


def _watch_master(session: GraspSession, stop: threading.Event, samples: list) -> None:
    while not stop.is_set():
        snapshot = session.master.loop.snapshot()
        samples.append((time.monotonic(), snapshot["time_s"], snapshot["force_n"][2],
                        session.slave.slave.phase.name))
        time.sleep(0.0005)


def test_link_loss_mid_grasp_stops_the_hand_and_zeroes_force_then_recovers():
    master_port, slave_port = free_udp_port(), free_udp_port()
    with UdpRelay(("127.0.0.1", master_port), ("127.0.0.1", slave_port)) as relay:
        settings = relayed_settings(relay, master_port, slave_port)
        script = ScriptedGrasp(push_s=1.0, hold_s=1.5, release_s=0.5)
        session = GraspSession(settings, sim=True, objects=("tennis_ball",), script=script,
                               ephemeral_ports=False)
        session.start()
        samples: list = []
        stop = threading.Event()
        watcher = threading.Thread(target=_watch_master, args=(session, stop, samples))
        try:
            slave = session.slave.slave
            deadline = time.monotonic() + 30
            # wait until the fingers are pressing on the ball (force fed back)
            while not samples or samples[-1][2] < 0.5:
                assert time.monotonic() < deadline, "no grasp force before the link loss"
                if not watcher.is_alive():
                    watcher.start()
                time.sleep(0.01)
            lost_at = time.monotonic()
            relay.set_impairment("both", Impairment(loss=1.0))
            time.sleep(0.4)
            relay.set_impairment("both", Impairment())
            restored_at = time.monotonic()
            time.sleep(0.4)
        finally:
            stop.set()
            watcher.join()
            session.stop()
    during = [s for s in samples if lost_at + 0.15 < s[0] < restored_at]
    assert during, "no samples during the loss"
    # Force is zero within the link timeout (0.1 s) plus margin, for as long as the loss lasts.
    assert all(force == 0.0 for _, _, force, _ in during)
    # The slave stopped the hand, and both came back when packets returned.
    assert slave.records[0].stops >= 1
    assert any(phase == "STOPPED" for *_, phase in during)
    after = [s for s in samples if s[0] > restored_at + 0.2]
    assert any(force > 0.5 for _, _, force, _ in after)
    assert any(phase == "GRASPING" for *_, phase in after)


def test_impaired_link_keeps_the_master_at_1khz_and_force_continuous():
    # 20 ms delay each way, 5 % loss, 2 ms jitter, some duplication and reordering.
    impairment = Impairment(delay_s=0.02, jitter_s=0.002, loss=0.05, duplicate=0.02,
                            reorder=0.02)
    master_port, slave_port = free_udp_port(), free_udp_port()
    with UdpRelay(("127.0.0.1", master_port), ("127.0.0.1", slave_port), impairment,
                  seed=3) as relay:
        settings = relayed_settings(relay, master_port, slave_port)
        session = GraspSession(settings, sim=True, objects=("tennis_ball", "rubber"),
                               ephemeral_ports=False)
        samples: list = []
        stop = threading.Event()
        session.start()
        watcher = threading.Thread(target=_watch_master, args=(session, stop, samples))
        watcher.start()
        started = time.monotonic()
        try:
            deadline = started + 60
            while not session.status()["done"]:
                assert "fault" not in session.status()
                assert time.monotonic() < deadline
                time.sleep(0.05)
            result = session.result()
            elapsed_s = time.monotonic() - started
        finally:
            stop.set()
            watcher.join()
            session.stop()
        relay_stats = relay.stats()
    assert relay_stats["a_to_b"]["lost"] > 0 and relay_stats["b_to_a"]["duplicated"] > 0
    assert result["link"]["lost"] > 0  # the master saw the losses
    # 1 kHz kept: the median period is 1 ms, and every 1 ms deadline of the run was either
    # served or (on a preempted machine, under the skip policy) skipped; none lost to the link.
    loop = result["master_loop"]
    assert loop["period_p50_us"] == pytest.approx(1000.0, rel=0.05)
    assert loop["ticks"] + loop["skipped_ticks"] == pytest.approx(elapsed_s * 1000, rel=0.15)
    # Bounded and continuous: never above the force limit, and between two snapshots the force
    # moved no more than the envelope's rate allows over the loop time between them (a late
    # tick is fed its actual period, so it may move further than 2 N).
    max_rate_n_per_s, limit_n = 2000.0, 8.0
    assert max(abs(force) for _, _, force, _ in samples) <= limit_n + 1e-9
    for (_, time_a_s, force_a, _), (_, time_b_s, force_b, _) in itertools.pairwise(samples):
        if time_b_s > time_a_s:
            allowed_n = max_rate_n_per_s * (time_b_s - time_a_s)
            assert abs(force_b - force_a) <= allowed_n * (1 + 1e-6) + 1e-9
    assert all(o["stiffness_estimated_n_per_m"] > 0 for o in result["objects"])


def test_the_session_records_falcon_hand_and_estimates_to_mcap(tmp_path):
    from telehaptic.recording import Recorder, read_recording

    path = tmp_path / "grasp.mcap"
    recorder = Recorder(path, "grasp")
    run_until_done(GraspSession(grasp_settings(), sim=True, objects=("foam",),
                                recorder=recorder))
    recorder.close()
    recording = read_recording(path)
    falcon = recording.series("/falcon")
    hand = recording.series("/hand")
    estimates = recording.series("/estimate")
    assert len(falcon["k_p"]) > 50 and len(hand["averaged_force_n"]) > 50
    assert sorted(estimates["finger"].tolist()) == [1, 2, 3]
    assert (estimates["stiffness_n_per_m"] > 0).all()
    assert [e["object"] for e in recording.events("object_estimated")] == ["foam"]


def test_falcon_over_a_pty_runs_the_driver_hardware_path():
    # open, firmware check, homing, the C++ loop on the tty fd: what runs on the robot laptop.
    result = run_until_done(GraspSession(grasp_settings(), sim=True,
                                         objects=("sponge", "tin_box"), falcon_over_pty=True))
    k_p = {o["name"]: o["k_p"] for o in result["objects"]}
    assert k_p["tin_box"] > 10 * k_p["sponge"]
    assert result["master_loop"]["ticks"] > 1000
