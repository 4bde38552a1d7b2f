"""``asv sim`` driven headless by MAVProxy on the GCS link: it sees a PX4, changes mode, arms.

MAVProxy is GPL-3, so it is not a project dependency: this test runs only where it is installed
(``pip install mavproxy`` into the venv, by hand).  MAVProxy 1.8.75's ``mode POSCTL`` fails against
any PX4 (it passes pymavlink's PX4 mode tuple where a number is expected), so the mode is changed with
its generic ``long DO_SET_MODE`` command, which sends the same COMMAND_LONG a PX4 ground station does.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest

from tests.simproc import MavClient, start_sim

pytest.importorskip("MAVProxy", reason="MAVProxy (GPL-3) is optional: pip install mavproxy to run this test")


def _mavproxy_cmd():
    exe = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable)) or shutil.which("mavproxy.py")
    if exe is None:
        pytest.skip("the MAVProxy package is importable but its mavproxy.py script is neither beside this "
                    "Python nor on PATH (a partial install): reinstall with pip install mavproxy")
    return [sys.executable, exe]


def test_mavproxy_headless_mode_change_and_arm(tmp_path):
    with start_sim(tmp_path, speed=1.0) as sim:
        cmd = _mavproxy_cmd() + [f"--master=udpin:127.0.0.1:{sim.gcs_port}", f"--state-basedir={tmp_path}",
                                 "--default-modules=mode,arm,cmdlong", "--nowait"]
        out_path = tmp_path / "mavproxy.out"
        with open(out_path, "w") as out:
            p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, text=True,
                                 cwd=tmp_path, env=dict(os.environ, MAVLINK20="1"))
        c = MavClient(sim.api_port)
        try:
            end = time.monotonic() + 30
            while "online system 1" not in out_path.read_text() and time.monotonic() < end:
                time.sleep(0.2)
            text = out_path.read_text()
            assert "Detected vehicle 1:1" in text and "Mode LOITER" in text   # PX4's AUTO.LOITER, as MAVProxy names it
            p.stdin.write("long DO_SET_MODE 1 3 0\n")                          # POSCTL
            p.stdin.flush()
            c.wait_mode("POSCTL", timeout_s=10)
            p.stdin.write("arm throttle\n")
            p.stdin.flush()
            c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.base_mode & 128, timeout_s=10)
            p.stdin.write("disarm\n")
            p.stdin.flush()
            c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not m.base_mode & 128, timeout_s=10)
            time.sleep(0.5)
            text = out_path.read_text()
            assert "ARMED" in text and "DISARMED" in text and "POSCTL>" in text   # its prompt shows the mode
        finally:
            c.close()
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
