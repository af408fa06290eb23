"""`telehaptic sim arcos` as a standalone program: serves until signalled, then exits 0.

The program is started as `python -m telehaptic.drivers.arcos.sim_main` (the same add_arguments
and main that `telehaptic sim arcos` runs), so that another package's import trouble in the
shared CLI cannot fail these tests; the registration itself is checked separately.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest
from telehaptic.drivers import arcos

SIM_MODULE = "telehaptic.drivers.arcos.sim_main"


def test_registered_as_telehaptic_sim_arcos():
    from telehaptic import cli

    assert cli.SIM_DEVICES["arcos"][0] == SIM_MODULE


@pytest.mark.parametrize("mode", ["pty", "tcp"])
def test_sim_serves_a_driver_and_stops_on_signal(mode):
    where = ["--pty"] if mode == "pty" else ["--tcp", "127.0.0.1:0"]
    process = subprocess.Popen(
        [sys.executable, "-m", SIM_MODULE, *where, "--sip-period", "0.05"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        url = process.stdout.readline().strip()
        assert url.startswith("/dev/") if mode == "pty" else url.startswith("tcp://127.0.0.1:")
        with arcos.connect(url, sync_step_timeout_s=0.5) as robot:
            assert robot.identity.subclass == "p3at-sh"
            assert robot.wait_for_sip(2.0).battery_v > 12
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_sim_rejects_a_bad_tcp_address():
    import argparse

    from telehaptic.drivers.arcos import sim_main

    parser = argparse.ArgumentParser()
    sim_main.add_arguments(parser)
    with pytest.raises(SystemExit, match="HOST:PORT"):
        sim_main.main(parser.parse_args(["--tcp", "nonsense"]))
