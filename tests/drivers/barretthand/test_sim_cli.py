"""`telehaptic sim barretthand --pty` serves the emulator until signalled."""

import signal
import subprocess
import sys

from telehaptic.drivers import barretthand

from telehaptic.cli import build_parser


def test_cli_parses_the_sim_command():
    args = build_parser().parse_args(
        ["sim", "barretthand", "--pty", "--object", "sponge", "--model", "bh8-262"])
    assert (args.object, args.model, args.pace) == ("sponge", "bh8-262", True)


def test_sim_serves_a_pty_and_stops_on_sigterm():
    process = subprocess.Popen(
        [sys.executable, "-m", "telehaptic", "sim", "barretthand", "--pty", "--object",
         "tin_box", "--model", "bh8-262", "--fast", "--no-pace"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        path = process.stdout.readline().strip()
        assert path.startswith("/dev/pts/"), process.stderr.read()
        with barretthand.connect(path, baud_switch_wait_s=0.01) as hand:
            assert hand.model.name == "BH8-262"
            hand.initialize("G")
            hand.close_fingers("G")
            # Tin box: the fingers stop early and the gauges read about 15 N.
            forces = hand.fingertip_forces_n()
            assert all(10.0 < f < 20.0 for f in forces.values())
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
