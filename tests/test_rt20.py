"""The cell's scheduling as hardware/cell.yaml settings (realtime.cpus, realtime.keep_awake), refused up front where
the host cannot give it; and the lockstep emulator's free run after a non-realtime command, which ran the just-armed
RTDE watchdog out while the host was merely slow (the flake of tests/test_hardware_emulator.py under load)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import can  # noqa: F401 - python-can and pyserial: test dependencies (the emulated cell); missing, this module errors
import pytest
import serial  # noqa: F401
import yaml
from benches import load_bench

from flickctl.domain.setup import throw_setup
from flickctl.errors import FlickctlError
from flickctl.hardware import realtime
from flickctl.hardware.config import load_hardware
from flickctl.hardware.emulated import ur_link
from flickctl.hardware.emulated.emulator import EmulatedCell
from flickctl.sim.noise import NoiseModel

ROOT = Path(__file__).resolve().parents[1]
CPUS = sorted(os.sched_getaffinity(0))


def _hardware_file(tmp_path, **realtime_fields) -> Path:
    data = yaml.safe_load((ROOT / "hardware" / "cell.yaml").read_text())
    data["realtime"].update(realtime_fields)
    p = tmp_path / "cell.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


# -- the settings ---------------------------------------------------------------------------------------------------

def test_the_shipped_file_pins_the_host_and_the_world_apart_without_pollers(hw):
    rt = hw.realtime
    assert rt.policy == "fifo" and rt.cpus.host == (0,) and rt.cpus.world == (1,) and not rt.keep_awake
    assert hw.source.endswith("cell.yaml")


def test_host_and_world_sharing_a_cpu_is_refused_naming_the_field(tmp_path):
    with pytest.raises(FlickctlError) as e:
        load_hardware(_hardware_file(tmp_path, cpus={"host": [0], "world": [0, 1]}))
    assert "realtime.cpus" in e.value.message and "share CPU(s) [0]" in e.value.message


def test_a_cpu_this_host_lacks_is_refused_before_anything_starts(tmp_path, lp):
    hw = load_hardware(_hardware_file(tmp_path, cpus={"host": [0], "world": [CPUS[-1] + 7]}))
    with pytest.raises(FlickctlError) as e:
        EmulatedCell(lp.profile, hw, noise=NoiseModel.default(), realtime=True)
    msg = e.value.message
    assert msg.startswith(str(tmp_path / "cell.yaml") + ": realtime.cpus.world: ")
    assert f"CPU {CPUS[-1] + 7} does not exist on this host" in msg and "\n" not in msg
    # on a real cell only the host's part counts: the same file's world CPUs are not checked there
    realtime.check_scheduling(hw)


def test_the_cli_refuses_a_missing_cpu_in_one_line_with_exit_2(tmp_path):
    f = _hardware_file(tmp_path, cpus={"host": [CPUS[-1] + 3]})
    r = subprocess.run([sys.executable, "-m", "flickctl", "throw", "--backend", "hardware", "--emulate", "--realtime",
                        "--hardware", str(f), "--object", "disc24", "--bucket", "bucket1", "--yes"], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if ln]
    assert len(lines) == 1 and "realtime.cpus.host" in lines[0] and "does not exist on this host" in lines[0]
    assert "Traceback" not in r.stderr


def test_fifo_without_the_privilege_is_refused_naming_the_policy(hw):
    """As a user without CAP_SYS_NICE or an rtprio limit (root here drops to nobody in a child process)."""
    if os.geteuid() != 0:
        pytest.skip("needs root to drop to an unprivileged user in a child process")
    code = ("import os, sys\n"
            "from flickctl.hardware.config import load_hardware\n"
            "from flickctl.hardware.realtime import check_scheduling\n"
            "from flickctl.errors import FlickctlError\n"
            f"hw = load_hardware({str(ROOT / 'hardware' / 'cell.yaml')!r})\n"
            "os.setgroups([]); os.setgid(65534); os.setuid(65534)  # imports done: nobody may not read the venv\n"
            "try:\n    check_scheduling(hw)\nexcept FlickctlError as e:\n    print(e.message); sys.exit(2)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stdout.startswith(f"{ROOT / 'hardware' / 'cell.yaml'}: realtime.policy: policy fifo asks SCHED_FIFO")
    assert "which this host refuses" in r.stdout
    # with policy none the same user is let through
    code_none = code.replace("check_scheduling(hw)", "check_scheduling(hw.model_copy(update={'realtime': "
                             "hw.realtime.model_copy(update={'policy': 'none'})}))")
    assert subprocess.run([sys.executable, "-c", code_none], timeout=60,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}).returncode == 0


def test_hardware_check_names_the_host_cpus_and_keep_awake(tmp_path):
    from flickctl.api import hardware_check

    def detail(hardware):
        rows = hardware_check(None, hardware, emulate=True)
        row = next(r for r in rows if r["check"] == "real-time scheduling")
        assert row["ok"], row
        return row["detail"]

    shipped = detail(None)  # hardware/cell.yaml: keep_awake off
    assert "cpus.host [0]" in shipped and "kept awake" not in shipped, shipped
    assert "cpus.host [0]; those CPUs kept awake" in detail(_hardware_file(tmp_path, keep_awake=True))


def test_the_bench_flags_override_the_file(hw):
    bench = load_bench("loop_timing")
    off = bench.with_overrides(hw, realtime=False, pin=False, keep_awake=False)
    assert off.realtime.policy == "none" and off.realtime.cpus.host is None and not off.realtime.keep_awake
    assert bench.with_overrides(hw) is hw  # no flag: the file as it is
    pinned = bench.with_overrides(off, pin=True)
    assert pinned.realtime.cpus.world == (CPUS[-1],) and pinned.realtime.cpus.host == tuple(CPUS[:-1])


# -- applied ------------------------------------------------------------------------------------------------------------

def _affinity(pid: int) -> set[frozenset[int]]:
    return {frozenset(os.sched_getaffinity(int(t))) for t in os.listdir(f"/proc/{pid}/task")}


def _sched(pid: int) -> int:
    return os.sched_getscheduler(pid)


@pytest.mark.skipif(len(CPUS) < 2, reason="pinning the host and the world apart needs two CPUs")
def test_the_realtime_cell_runs_where_the_file_says(lp, hw_slow_watchdog):
    # placement, not timing: with policy none and the pollers on, the host's I/O thread can go unscheduled for more
    # than the shipped watchdog's 8 ms between prepare's setWatchdog and its kick (CI, 18 Dec): 10 Hz (conftest.py)
    hw = hw_slow_watchdog
    host, world = {CPUS[0]}, {CPUS[1]}
    hw2 = hw.model_copy(update={"realtime": hw.realtime.model_copy(update={
        "cpus": hw.realtime.cpus.model_copy(update={"host": (CPUS[0],), "world": (CPUS[1],)}),
        "keep_awake": True, "policy": "none"})})
    cell = EmulatedCell(lp.profile, hw2, noise=NoiseModel.default(), realtime=True)
    try:
        assert _affinity(cell.devices.pid) == {frozenset(world)}
        assert _affinity(cell.devices.info["drives_pid"]) == {frozenset(host)}
        assert _affinity(cell.rtde.fake.pid) == {frozenset(host)}
        awake = cell.world_awake.pids
        assert len(awake) == 1 and _affinity(awake[0]) == {frozenset(world)} and _sched(awake[0]) == os.SCHED_IDLE
        backend = cell.make_backend()
        before = os.sched_getaffinity(0)
        with backend:
            setup, _ = throw_setup(lp.profile, "disc24", math.radians(25))
            backend.reset(setup)
            arm = backend.arm
            assert os.sched_getaffinity(0) == host  # the loop thread, pinned by prepare
            assert arm.affinity["arm I/O thread"] == f"CPU {CPUS[0]}"
            assert any(k.startswith("ur_rtde thread") for k in arm.affinity)
            host_awake = arm._awake.pids
            assert _affinity(host_awake[0]) == {frozenset(host)} and _sched(host_awake[0]) == os.SCHED_IDLE
        assert os.sched_getaffinity(0) == before  # given back at disconnect
        assert all(not os.path.exists(f"/proc/{p}") or _zombie(p) for p in host_awake)
    finally:
        cell.close()
    time.sleep(0.1)
    assert all(not os.path.exists(f"/proc/{p}") or _zombie(p) for p in awake)


def _zombie(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().split(")")[-1].split()[0] == "Z"
    except OSError:
        return True


def test_a_keep_awake_poller_ends_when_its_owner_dies():
    code = ("import sys, time; sys.path.insert(0, %r)\n"
            "from flickctl.hardware.realtime import KeepAwake\n"
            "k = KeepAwake([%d]); print(k.pids[0], flush=True); time.sleep(60)\n") % (str(ROOT), CPUS[0])
    owner = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    poller = None
    try:
        poller = int(owner.stdout.readline())
        assert _sched(poller) == os.SCHED_IDLE
        owner.kill()
        owner.wait()
        deadline = time.monotonic() + 5
        while os.path.exists(f"/proc/{poller}") and not _zombie(poller) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not os.path.exists(f"/proc/{poller}") or _zombie(poller)
    finally:
        owner.kill()
        if poller is not None and os.path.exists(f"/proc/{poller}") and not _zombie(poller):
            os.kill(poller, 9)  # the guard failed: leave no spinning poller behind


# -- the lockstep free run after a non-realtime command ------------------------------------------------------------------

def test_a_slow_host_after_set_watchdog_does_not_run_the_lockstep_watchdog_out(lp, hw, monkeypatch):
    """The flake: `kickWatchdog failed: returned False` in URArm.prepare at load ~8. In lockstep the controller ran
    free for a 6 ms wall-clock tail after setWatchdog returned, plus however long the host then took to end the free
    run: past the watchdog's 8 ms under load, the program stopped before prepare's kick; and it cycled on while the
    host was slow to send the command or to answer "done" with its clear. The host here is slow (30 ms) after the
    free run began and after the call returned, every time: the controller must cycle only while its script works
    on the command, and end the free run at ur_rtde's clear by itself, in controller time."""
    enter, exit_ = ur_link.URLink._Free.__enter__, ur_link.URLink._Free.__exit__

    def slow_enter(self):
        enter(self)
        time.sleep(0.03)  # the host descheduled after the free run began, before ur_rtde sent the command

    def slow_exit(self, *exc):
        time.sleep(0.03)  # the host descheduled just after the call returned
        return exit_(self, *exc)

    monkeypatch.setattr(ur_link.URLink._Free, "__enter__", slow_enter)
    monkeypatch.setattr(ur_link.URLink._Free, "__exit__", slow_exit)
    cell = EmulatedCell(lp.profile, hw, noise=NoiseModel.default())
    try:
        backend = cell.make_backend()
        with backend:
            setup, _ = throw_setup(lp.profile, "disc24", math.radians(25))
            for _ in range(3):
                time.sleep(0.3)  # the I/O thread holds the arm (speedL(0), after 0.2 s): the last command
                t0 = cell.rtde.fake.time_s
                backend.reset(setup)  # prepare: setWatchdog, then the kick
                assert not cell.rtde.fake.watchdog_tripped
                assert cell.rtde.fake.program_running
                # controller time ran only while the host waited in its calls (a few cycles), not for its 30 ms
                assert cell.rtde.fake.time_s - t0 < 0.03
    finally:
        cell.close()
