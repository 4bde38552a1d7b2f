"""Start ``asv companion`` as its own process (benchmarks and tests), ready when it prints its ready line.

    with start_companion(work_dir, autopilot_url=sim.api_url, speed=3.0,
                         extra=["--set", "mapping.enabled=false"]) as cp:
        cp.zenoh_endpoint   # where operators connect (a free loopback port)
        cp.run_dir          # its run folder
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

from asv.launchers.ports import free_tcp_port
from asv.launchers.sim import LaunchError, child_env

READY_MARK = "asv companion: ready"


@dataclass
class CompanionProcess:
    proc: subprocess.Popen
    stderr_path: Path
    run_dir: Path
    zenoh_endpoint: str
    vehicle_id: str

    def stderr_text(self) -> str:
        try:
            return self.stderr_path.read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout_s: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


@contextmanager
def start_companion(work_dir: str | Path, *, autopilot_url: str, speed: float = 1.0, vehicle_id: str = "asv1",
                    extra: Sequence[str] = (), ready_timeout_s: float = 60.0) -> Iterator[CompanionProcess]:
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    run_dir = work / f"companion-{vehicle_id}-{port}"
    err_path = work / f"companion-{vehicle_id}-{port}.stderr"
    cmd = [sys.executable, "-m", "asv", "companion", "--autopilot", autopilot_url, "--speed", repr(float(speed)),
           "--run-dir", str(run_dir), "--vehicle-id", vehicle_id, "--zenoh-listen", ep, *extra]
    with open(err_path, "wb") as err:
        proc = subprocess.Popen(cmd, cwd=str(work), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=err, env=child_env())
    cp = CompanionProcess(proc, err_path, run_dir, ep, vehicle_id)
    try:
        t0 = time.monotonic()
        while READY_MARK not in cp.stderr_text():
            if proc.poll() is not None:
                raise LaunchError(f"asv companion exited with {proc.returncode}:\n{cp.stderr_text()[-3000:]}")
            if time.monotonic() - t0 > ready_timeout_s:
                raise LaunchError(f"asv companion not ready within {ready_timeout_s:g} s:\n{cp.stderr_text()[-3000:]}")
            time.sleep(0.05)
        yield cp
    finally:
        cp.stop()


__all__ = ["CompanionProcess", "READY_MARK", "start_companion"]
