"""``asv.launchers.px4`` without flying: typed errors for a missing SITL folder and for a PX4 that exits before
it is ready (a stand-in ``run.sh`` that fails the way a broken install does - a test double, since a real
PX4 cannot be made to fail on purpose), instance locks between parallel runs, busy ports skipped, and a
real PX4 started, found ready on its API port, and stopped with nothing left running."""

from __future__ import annotations

import os
import socket
import stat

import pytest

from asv.launchers import px4 as L
from tests.px4fixture import require_sitl


def _fake_sitl(tmp_path, script: str):
    d = tmp_path / "fake-sitl"
    (d / "bin").mkdir(parents=True)
    (d / "etc" / "init.d-posix").mkdir(parents=True)
    (d / "etc" / "init.d-posix" / "rcS").write_text("")
    px4 = d / "bin" / "px4"
    px4.write_text("#!/bin/sh\nexit 0\n")
    px4.chmod(px4.stat().st_mode | stat.S_IEXEC)
    (d / "run.sh").write_text(script)
    return d


def test_missing_sitl_folder_is_a_typed_error(tmp_path):
    with pytest.raises(L.Px4SitlMissing, match="not found"):
        L.check_sitl_dir(tmp_path / "nowhere")
    d = tmp_path / "half"
    d.mkdir()
    (d / "run.sh").write_text("")
    with pytest.raises(L.Px4SitlMissing, match="bin/px4"):
        L.check_sitl_dir(d)
    with pytest.raises(L.Px4SitlMissing):
        with L.start_px4(tmp_path / "w", sitl_dir=tmp_path / "nowhere"):
            pass


def test_px4_exiting_before_ready_reports_its_log_and_frees_the_instance(tmp_path):
    sitl = _fake_sitl(tmp_path, "#!/bin/bash\necho 'INFO  [px4] instance: '$PX4_INSTANCE\n"
                                "echo 'ERROR [init] simulator_sih failed to start'\nexit 3\n")
    with pytest.raises(L.Px4SitlExited) as ei:
        with L.start_px4(tmp_path / "w", sitl_dir=sitl, ready_timeout_s=20):
            pass
    assert ei.value.returncode == 3
    assert "simulator_sih failed to start" in ei.value.log_tail and "simulator_sih failed" in str(ei.value)
    n = int(ei.value.log_tail.split("instance: ")[1].split()[0])
    lock = L.InstanceLock(n)
    assert lock.try_acquire()          # released after the failure
    lock.release()


def test_not_ready_in_time_is_a_timeout_naming_what_is_missing(tmp_path):
    sitl = _fake_sitl(tmp_path, "#!/bin/bash\necho 'INFO  [commander] Ready for takeoff!'\nexec sleep 30\n")
    with pytest.raises(L.Px4SitlTimeout, match="heartbeat on UDP"):
        with L.start_px4(tmp_path / "w", sitl_dir=sitl, ready_timeout_s=1.5, stop_grace_s=2):
            pass


def test_instances_are_locked_and_busy_ports_are_skipped(tmp_path):
    a = L.claim_instance(lock_dir=tmp_path)
    try:
        b = L.claim_instance(lock_dir=tmp_path)
        try:
            assert a.instance != b.instance
            with pytest.raises(L.NoFreeInstance, match="locked"):
                L.claim_instance(a.instance, lock_dir=tmp_path)
        finally:
            b.release()
        # an instance whose API port is taken by someone else is not offered
        c = L.claim_instance(lock_dir=tmp_path)     # a free one (a is still held)
        n = c.instance
        c.release()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", L.Px4Ports.of(n).api_port))
            with pytest.raises(L.NoFreeInstance, match="ports in use"):
                L.claim_instance(n, lock_dir=tmp_path)
    finally:
        a.release()
    with pytest.raises(ValueError):
        L.Px4Ports.of(10)


@pytest.mark.px4
def test_real_px4_starts_ready_and_stops_cleanly(tmp_path):
    require_sitl()
    with L.start_px4(tmp_path) as px4:
        assert px4.alive() and px4.ready_after_s < 30
        assert px4.heartbeat is not None and px4.heartbeat.autopilot == 12
        assert L.READY_MARK in px4.log_text()
        assert f"udp port {px4.ports.api_local_port} remote port {px4.api_port}" in px4.log_text()
        pid = px4.pid
        # the instance is ours: nobody else can take it while it runs
        with pytest.raises(L.NoFreeInstance):
            L.claim_instance(px4.instance)
    assert px4.returncode is not None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    left = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.readlink(f"/proc/{d}/cwd").startswith(str(px4.work_dir)):
                    left.append(d)
            except OSError:
                pass
    assert left == []                                    # nothing of it left running in its folder
