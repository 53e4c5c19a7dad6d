"""tools/vcan-vm on the host: its command line, and the host half of its guest protocol against a fake qemu.

No guest boots here (that takes 5-10 s under TCG plus the kernel download). A fake qemu plays the guest's part
of the protocol (console markers, stdout/stderr ports, the status file) or hangs, so exit-status passing,
output relaying, timeouts and Ctrl-C are checked in a second. The real guest runs in .ci/run (docs/vcan-vm.md).
"""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import ModuleType

import pytest
from interrupts import default_sigint

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops

TOOLS = Path(__file__).resolve().parents[1] / "tools"
VCAN_VM = TOOLS / "vcan-vm"

FAKE_QEMU = r'''#!/usr/bin/env python3
"""Plays the guest side of vcan-vm's protocol, as told by FAKE_QEMU_MODE."""
import os, re, sys, time
from pathlib import Path

argv = sys.argv[1:]
run = Path(re.search(r"vcanvm_run=(\S+)", argv[argv.index("-append") + 1]).group(1))
con, out, err = (open(a.split("path=", 1)[1], "wb", buffering=0) for a in argv if a.startswith("file,id="))
Path(os.environ["FAKE_QEMU_PIDFILE"]).write_text(str(os.getpid()))
mode = os.environ["FAKE_QEMU_MODE"]
con.write(b"SeaBIOS noise\n\x1b[2J[    0.000000] Linux version fake\n")
if mode == "hang":
    time.sleep(600)
if mode == "fail":
    con.write(b"VCANVM:BOOTED\nVCANVM:FAIL insmod vcan failed\n")
    sys.exit(0)
con.write(b"VCANVM:BOOTED\nVCANVM:READY\n")
if mode == "crash":
    sys.exit(1)
if mode == "slow":
    time.sleep(600)
out.write(b"to stdout\n" + (run / "run.sh").read_bytes())
err.write(b"to stderr\n")
(run / "status").write_text("7\n")
con.write(b"VCANVM:EXIT 7\n[    5.0] reboot: Power down\n")
'''


def load_tool() -> ModuleType:
    """tools/vcan_vm.py as a module, for its pure functions."""
    spec = importlib.util.spec_from_file_location("vcan_vm", TOOLS / "vcan_vm.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("vcan_vm", module)  # dataclasses look their module up while it executes
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def fake_host(tmp_path: Path) -> dict[str, str]:
    """An environment where tools/vcan-vm finds a fake qemu, a fake busybox and a cached fake kernel."""
    qemu = tmp_path / "qemu"
    qemu.write_text(FAKE_QEMU)
    qemu.chmod(0o755)
    busybox = tmp_path / "busybox"
    busybox.write_bytes(b"\x7fELF fake busybox")
    cache = tmp_path / "cache"
    kernel = cache / "kernels" / "fake-kernel"
    (kernel / "modules").mkdir(parents=True)
    (kernel / "boot-image").write_bytes(b"fake kernel")
    (kernel / "modules.order").write_text("\n")
    (kernel / "release").write_text("0.0-fake\n")
    (cache / "current-kernel").write_text("fake-kernel\n")
    # a candump on PATH, so that the tool finds can-utils "installed" and never runs apt-get on the real host
    # (on a machine without can-utils it did, and its "installing" line reached stderr)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "candump").write_text("#!/bin/sh\nexit 0\n")
    (bin_dir / "candump").chmod(0o755)
    return {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}",
            "VCAN_VM_QEMU": str(qemu), "VCAN_VM_BUSYBOX": str(busybox),
            "VCAN_VM_CACHE": str(cache), "FAKE_QEMU_PIDFILE": str(tmp_path / "qemu.pid")}


def run_tool(args: list[str], env: dict[str, str] | None = None,
             timeout: float = 30) -> subprocess.CompletedProcess[str]:
    """Run tools/vcan-vm with args, capturing its output."""
    return subprocess.run([str(VCAN_VM), *args], capture_output=True, text=True, env=env, timeout=timeout,
                          check=False)


def assert_gone(pidfile: Path) -> None:
    pid = int(pidfile.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_help_names_the_options_and_exit_codes() -> None:
    result = run_tool(["--help"])
    assert result.returncode == 0
    for word in ("--setup", "--smp", "--mem", "--timeout", "--native-if-possible", "-- COMMAND", "124", "125"):
        assert word in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [([], "no COMMAND given"), (["--smp", "0", "--", "true"], "must be >= 1"),
     (["--timeout", "-3", "--", "true"], "must be >= 0"), (["--vcan", "bad name!", "--", "true"], "--vcan"),
     (["--env", "1X=2", "--", "true"], "not a variable name")],
    ids=["no-command", "zero-cpus", "negative-timeout", "bad-interface", "bad-env"],
)
def test_bad_command_line_exits_2_with_one_message(args: list[str], message: str) -> None:
    result = run_tool(args)
    assert result.returncode == 2
    assert message in result.stderr.strip().splitlines()[-1]


def test_command_status_and_both_streams_come_back_from_the_guest(fake_host: dict[str, str],
                                                                   tmp_path: Path) -> None:
    fake_host["FAKE_QEMU_MODE"] = "ok"
    result = run_tool(["--", "python3", "-m", "pytest", "it's quoted"], fake_host)
    assert result.returncode == 7
    assert result.stdout.startswith("to stdout\n")
    assert result.stderr == "to stderr\n", "guest console noise or markers leaked into stderr"
    assert f"cd -- {os.getcwd()}" in result.stdout
    assert "exec python3 -m pytest 'it'\"'\"'s quoted'" in result.stdout
    assert not list((tmp_path / "cache" / "runs").glob("run-*")), "run dir left behind after a clean run"


def test_guest_that_never_gets_ready_is_killed_after_the_boot_timeout(fake_host: dict[str, str],
                                                                     tmp_path: Path) -> None:
    fake_host["FAKE_QEMU_MODE"] = "hang"
    # the fake guest hangs for 600 s: without the boot timeout run_tool's own 30 s limit would raise
    result = run_tool(["--boot-timeout", "1", "--", "true"], fake_host)
    assert result.returncode == 124
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "did not get ready within 1 s" in lines[0] and "console.log" in lines[0]
    assert_gone(tmp_path / "qemu.pid")


def test_command_running_past_the_timeout_is_killed(fake_host: dict[str, str], tmp_path: Path) -> None:
    fake_host["FAKE_QEMU_MODE"] = "slow"
    result = run_tool(["--timeout", "1.5", "--", "sleep", "600"], fake_host)
    assert result.returncode == 124
    assert "exceeded --timeout 1.5 s" in result.stderr
    assert_gone(tmp_path / "qemu.pid")


def test_guest_setup_failure_and_crash_are_reported_as_125(fake_host: dict[str, str]) -> None:
    fake_host["FAKE_QEMU_MODE"] = "fail"
    failed = run_tool(["--", "true"], fake_host)
    assert failed.returncode == 125
    assert "guest setup failed: insmod vcan failed" in failed.stderr
    fake_host["FAKE_QEMU_MODE"] = "crash"
    crashed = run_tool(["--", "true"], fake_host)
    assert crashed.returncode == 125
    assert "guest stopped before the command finished" in crashed.stderr


def test_ctrl_c_kills_qemu_and_exits_130(fake_host: dict[str, str], tmp_path: Path) -> None:
    fake_host["FAKE_QEMU_MODE"] = "slow"
    proc = subprocess.Popen([str(VCAN_VM), "--", "sleep", "600"], env=fake_host, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    pidfile = tmp_path / "qemu.pid"
    deadline = time.monotonic() + 60  # the guest is up (the tool's signal handlers are set before it starts)
    while not pidfile.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert pidfile.exists()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "interrupted by SIGINT; qemu killed" in err
    assert_gone(pidfile)


def test_native_if_possible_runs_the_command_directly_when_the_interface_is_up() -> None:
    # lo is up on every Linux host, so it stands in for a host vcan0 here.
    result = run_tool(["--native-if-possible", "--vcan", "lo", "--", sys.executable, "-c",
                       "import os, sys; print(os.environ.get('VCAN_VM', 'native')); sys.exit(3)"])
    assert result.returncode == 3
    assert result.stdout == "native\n"
    assert "running the command natively" in result.stderr


def test_run_script_reproduces_cwd_environment_and_arguments_exactly(tmp_path: Path) -> None:
    tool = load_tool()
    args = ["it's", "$HOME", "a b", "*", ""]
    script = tool.run_script(tmp_path, {"X_VAR": "x 'y' $z"}, [sys.executable, "-c",
                             "import os, sys; print(repr((os.getcwd(), os.environ['X_VAR'], sys.argv[1:])))",
                             *args], 0, 0)
    (tmp_path / "run.sh").write_text(script)
    result = subprocess.run(["sh", str(tmp_path / "run.sh")], capture_output=True, text=True, cwd="/",
                            check=True)
    assert result.stdout.strip() == repr((str(tmp_path), "x 'y' $z", args))


def test_modules_load_after_their_dependencies_and_builtins_are_skipped() -> None:
    tool = load_tool()
    deps = {"9p": ["netfs", "9pnet"], "9pnet": [], "netfs": ["fscache"], "fscache": [], "vcan": ["can_dev"],
            "can_dev": [], "can_raw": ["can"], "can": []}
    order = tool.load_order(deps.__getitem__, set(deps), ["9p", "can_raw", "vcan", "absent_optional"],
                            builtin={"fscache"}, required=["9p", "vcan"])
    assert sorted(order) == sorted(set(deps) - {"fscache"})
    for name, needs in deps.items():
        for dep in needs:
            if dep in order:
                assert order.index(dep) < order.index(name), f"{name} loaded before its dependency {dep}"
    with pytest.raises(tool.ToolError, match="kernel module vcan"):
        tool.load_order(deps.__getitem__, set(deps) - {"vcan"}, ["vcan"], builtin=set(), required=["vcan"])


def test_modinfo_depends_reads_the_modinfo_section() -> None:
    tool = load_tool()
    modinfo = b"license=GPL\0depends=can-dev,can\0name=vcan\0"
    shstrtab = b"\0.modinfo\0.shstrtab\0"
    body = modinfo + shstrtab
    shoff = 64 + len(body)

    def section(name: int, offset: int, size: int) -> bytes:
        return (name.to_bytes(4, "little") + (1).to_bytes(4, "little") + bytes(16) + offset.to_bytes(8, "little")
                + size.to_bytes(8, "little") + bytes(24))

    header = bytearray(64)
    header[:5] = b"\x7fELF\x02"
    header[0x28:0x30] = shoff.to_bytes(8, "little")
    header[0x3A:0x40] = (64).to_bytes(2, "little") + (3).to_bytes(2, "little") + (2).to_bytes(2, "little")
    sections = bytes(64) + section(1, 64, len(modinfo)) + section(10, 64 + len(modinfo), len(shstrtab))
    assert tool.modinfo_depends(bytes(header) + body + sections) == ["can_dev", "can"]


def test_initramfs_archive_is_valid_newc_cpio() -> None:
    tool = load_tool()
    archive = tool.cpio_newc([("bin", 0o040755, b"", 0), ("init", 0o100755, b"#!/bin/sh\n", 0),
                              ("dev/console", 0o020600, b"", os.makedev(5, 1))])
    entries, pos = [], 0
    while True:
        assert archive[pos:pos + 6] == b"070701"
        fields = [int(archive[pos + 6 + 8 * i:pos + 14 + 8 * i], 16) for i in range(13)]
        namesize, filesize = fields[11], fields[6]
        name = archive[pos + 110:pos + 110 + namesize - 1].decode()
        pos = (pos + 110 + namesize + 3) // 4 * 4
        data = archive[pos:pos + filesize]
        pos = (pos + filesize + 3) // 4 * 4
        if name == "TRAILER!!!":
            break
        entries.append((name, fields[1], data, (fields[9], fields[10])))
    assert pos == len(archive)
    assert entries == [("bin", 0o040755, b"", (0, 0)), ("init", 0o100755, b"#!/bin/sh\n", (0, 0)),
                       ("dev/console", 0o020600, b"", (5, 1))]
