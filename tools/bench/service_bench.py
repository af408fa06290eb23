"""Service framework costs, each against a floor measured in the same run.

    python tools/bench/service_bench.py

- recording: schema-checked MCAP writes per second vs plain json.dumps of the same message
  (the floor every JSON recorder pays);
- status socket: one `status` round trip vs a bare unix-socket echo round trip;
- supervisor: one poll of N sessions (status + healthy + notifications) vs calling the N
  sessions' status() and healthy() directly;
- config: validating the full example vs parsing it with tomllib alone.
"""

from __future__ import annotations

import io
import json
import socket
import tempfile
import threading
import time
from pathlib import Path

from telehaptic.config import ServiceSettings, example_toml, settings_from_mapping, tomllib
from telehaptic.recording import SCHEMAS, Recorder
from telehaptic.service import Notifier, Service, StructuredLog
from telehaptic.status import StatusServer, query_status


def best_of(fn, repeats=5):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_recording(tmp: Path) -> None:
    message = {"finger_angles_rad": [0.1, 0.2, 0.3, 1.0], "fingertip_force_n": [0.5, 0.4, 0.3],
               "averaged_force_n": 0.4}
    n = 20000
    floor = best_of(lambda: [json.dumps(message) for _ in range(n)])
    rec = Recorder(tmp / "bench.mcap", "bench")
    rec.add_channel("/hand", SCHEMAS["telehaptic.Hand"])
    cost = best_of(lambda: [rec.write("/hand", message) for _ in range(n)])
    rec.close()
    print(f"recording: {n / cost:,.0f} msg/s ({cost / n * 1e6:.1f} us each); json.dumps floor "
          f"{n / floor:,.0f} msg/s; ratio {cost / floor:.1f}x the floor; 1 kHz Hand channel "
          f"uses {1000 * cost / n * 100:.2f} % of a core")


class Steady:
    def __init__(self, name):
        self.name = name

    def start(self): pass
    def stop(self): pass
    def safe_state(self): pass

    def status(self):
        return {"state": "ok", "loops": {"main": {"rate_hz": 1000.0, "overruns": 0}}}

    def healthy(self): return True


def bench_status(tmp: Path) -> None:
    snapshot = {"service": {"pid": 1}, "sessions": {f"s{i}": {"state": "running", "status": {
        "loops": {"main": {"rate_hz": 1000.0, "lateness_max_s": 1e-4}}}} for i in range(3)}}
    path = tmp / "status.sock"
    n = 300
    with StatusServer(path, lambda: snapshot):
        cost = best_of(lambda: [query_status(path) for _ in range(n)], 3)
    echo_path = str(tmp / "echo.sock")
    server = socket.socket(socket.AF_UNIX)
    server.bind(echo_path)
    server.listen(8)

    def echo():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                conn.sendall(conn.recv(64))

    threading.Thread(target=echo, daemon=True).start()

    def one_echo():
        with socket.socket(socket.AF_UNIX) as c:
            c.connect(echo_path)
            c.sendall(b"status\n")
            c.recv(64)

    floor = best_of(lambda: [one_echo() for _ in range(n)], 3)
    server.close()
    print(f"status socket: {cost / n * 1e6:.0f} us per query; bare connect+echo "
          f"{floor / n * 1e6:.0f} us; ratio {cost / floor:.1f}x")


def bench_supervisor() -> None:
    sessions = [Steady(f"s{i}") for i in range(3)]
    service = Service(sessions, ServiceSettings(), StructuredLog(stream=io.StringIO()),
                      Notifier(environ={}))
    for slot in service._slots:
        service._begin_start(slot, 0.0)
        slot.worker.join()
        service._check_start(slot, 0.0)
    n = 20000

    def poll():
        now = time.monotonic()
        for slot in service._slots:
            service._supervise(slot, now)
        service._update_notifications(now)

    cost = best_of(lambda: [poll() for _ in range(n)])
    def direct():
        for session in sessions:
            session.status()
            session.healthy()

    floor = best_of(lambda: [direct() for _ in range(n)])
    print(f"supervisor: {cost / n * 1e6:.1f} us per poll of 3 sessions (direct calls "
          f"{floor / n * 1e6:.1f} us; ratio {cost / floor:.1f}x); at the default 50 ms period "
          f"that is {cost / n / 0.05 * 100:.3f} % of a core")


def bench_config() -> None:
    text = example_toml()
    n = 200
    floor = best_of(lambda: [tomllib.loads(text) for _ in range(n)])
    cost = best_of(lambda: [settings_from_mapping(tomllib.loads(text)) for _ in range(n)])
    print(f"config: {cost / n * 1e3:.2f} ms to parse + validate the full example "
          f"(tomllib alone {floor / n * 1e3:.2f} ms; ratio {cost / floor:.1f}x)")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        bench_recording(Path(tmp))
        bench_status(Path(tmp))
    bench_supervisor()
    bench_config()


if __name__ == "__main__":
    main()
