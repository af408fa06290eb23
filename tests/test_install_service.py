"""`telehaptic install-service` and the systemd unit it installs."""

from __future__ import annotations

import argparse
import io
import shutil
import subprocess
from contextlib import redirect_stdout
from pathlib import Path

import pytest

from telehaptic import install_service
from telehaptic.config import Settings, load_settings

REPO_SYSTEM = Path(__file__).resolve().parents[1] / "tools" / "system"


def run_cli(argv):
    # The command's own parser (telehaptic.cli imports every command; keep these tests to ours).
    parser = argparse.ArgumentParser()
    install_service.add_arguments(parser)
    args = parser.parse_args(argv)
    out = io.StringIO()
    with redirect_stdout(out):
        code = install_service.main(args)
    return code, out.getvalue()


def unit_directives(text: str) -> dict[str, list[str]]:
    directives: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(("#", "[")) and "=" in line:
            key, _, value = line.partition("=")
            directives.setdefault(key, []).append(value)
    return directives


def test_system_files_come_from_the_source_of_truth():
    assert install_service.system_files_dir() == REPO_SYSTEM


def test_dry_run_writes_nothing(tmp_path):
    code, out = run_cli(["--prefix", str(tmp_path), "--dry-run"])
    assert code == 0
    assert list(tmp_path.iterdir()) == []
    assert f"would install {tmp_path}/etc/systemd/system/telehaptic.service (0644)" in out
    for rule in sorted((REPO_SYSTEM / "udev").glob("*.rules")):
        assert f"{tmp_path}/etc/udev/rules.d/{rule.name}" in out


def test_install_into_a_prefix(tmp_path):
    code, _ = run_cli(["--prefix", str(tmp_path), "--exec", "/opt/th/bin/telehaptic"])
    assert code == 0
    unit = (tmp_path / "etc/systemd/system/telehaptic.service").read_text()
    assert unit_directives(unit)["ExecStart"] == [
        "/opt/th/bin/telehaptic run --config /etc/telehaptic/telehaptic.toml --no-live"]
    rules = sorted(p.name for p in (REPO_SYSTEM / "udev").glob("*.rules"))
    assert rules, "tools/system/udev holds the device rules"
    installed = sorted(p.name for p in (tmp_path / "etc/udev/rules.d").iterdir())
    assert installed == rules
    for name in rules:
        assert (tmp_path / "etc/udev/rules.d" / name).read_bytes() == \
            (REPO_SYSTEM / "udev" / name).read_bytes()
    config = tmp_path / "etc/telehaptic/telehaptic.toml"
    assert load_settings(config) == Settings()


def test_existing_config_is_kept(tmp_path):
    config = tmp_path / "etc/telehaptic/telehaptic.toml"
    config.parent.mkdir(parents=True)
    config.write_text("[guidance]\nsigma = 0.3\n")
    code, out = run_cli(["--prefix", str(tmp_path)])
    assert code == 0 and "keep" in out
    assert config.read_text() == "[guidance]\nsigma = 0.3\n"


def test_default_exec_is_this_installation():
    command = install_service.telehaptic_command()
    assert "telehaptic" in command
    unit = install_service.plan_install(Path("/stage"))[0]
    assert f"ExecStart={command} run " in unit.content.decode()


def test_unit_has_the_required_policy():
    d = unit_directives((REPO_SYSTEM / "telehaptic.service").read_text())
    assert d["Type"] == ["notify"] and d["NotifyAccess"] == ["main"]
    assert d["WatchdogSec"] and d["Restart"] == ["on-failure"]
    assert d["StartLimitBurst"] and d["StartLimitIntervalSec"]
    assert d["LimitMEMLOCK"] == ["infinity"] and int(d["LimitRTPRIO"][0]) > 0
    assert "CPUSchedulingPolicy" not in d  # only the C++ render thread goes real-time
    assert "RestrictRealtime" not in d and "PrivateDevices" not in d
    assert d["ProtectSystem"] == ["strict"]
    assert {"/etc/telehaptic"} <= {p.lstrip("-") for p in d["ReadWritePaths"]}
    assert set(d["SupplementaryGroups"][0].split()) >= {"dialout", "plugdev", "video"}
    allowed = {entry.split()[0] for entry in d["DeviceAllow"]}
    assert {"char-ttyUSB", "char-hidraw", "char-video4linux"} <= allowed
    assert d["RuntimeDirectory"] == ["telehaptic"] and d["StateDirectory"] == ["telehaptic"]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_installed_unit_passes_systemd_analyze(tmp_path):
    run_cli(["--prefix", str(tmp_path), "--exec", shutil.which("true") or "/bin/true"])
    unit = tmp_path / "etc/systemd/system/telehaptic.service"
    result = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                            text=True, timeout=60, check=False)
    problems = [line for line in (result.stdout + result.stderr).splitlines()
                if "telehaptic.service" in line]
    assert not problems, problems


def test_missing_groups_are_left_out_of_the_unit():
    (unit,) = [i for i in install_service.plan_install(
        Path("/stage"), command="/bin/th", groups={"dialout", "video", "users"})
        if i.destination.name == "telehaptic.service"]
    assert unit_directives(unit.content.decode())["SupplementaryGroups"] == ["dialout video"]
    (kept,) = [i for i in install_service.plan_install(Path("/stage"), command="/bin/th")
               if i.destination.name == "telehaptic.service"]
    groups = unit_directives(kept.content.decode())["SupplementaryGroups"][0].split()
    assert groups == ["dialout", "plugdev", "video", "input"]
