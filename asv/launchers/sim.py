"""Start ``asv sim`` as its own process (``asv demo``, the benchmarks and the tests all launch it this way).

    with start_sim(work_dir, speed=3.0) as sim:
        # the sim's API link sends to 127.0.0.1:sim.api_port: listen there (udpin://:api_port)
        ...
    # on exit: SIGTERM, wait, kill if needed; LaunchError on an unclean exit unless check_exit=False

The process runs ``[sys.executable, "-m", "asv", "sim", "--api-port", P, "--gcs-port", Q,
"--zenoh-listen", "tcp/127.0.0.1:Z", "--state-dir", work_dir/..., ...]`` with free ports, logs its
stderr to a file under ``work_dir`` (``stderr_text()``), and is "up" when it writes its ready line
(``asv sim: ready``) to stderr, which it does once both MAVLink links are bound and the loop runs.
Parameters persist in the state dir, so two ``start_sim`` calls with the same ``work_dir`` (and
``state_name``) see each other's parameter changes, like restarts of a real autopilot.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

from asv.launchers.ports import free_tcp_port, free_udp_port

READY_MARK = "asv sim: ready"


class LaunchError(RuntimeError):
    """A child process did not start, was not ready in time, or did not end cleanly."""


def child_env(extra: dict | None = None) -> dict:
    """The environment of a child process of ours: MAVLink 2, unbuffered output."""
    env = dict(os.environ)
    env["MAVLINK20"] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    if extra:
        env.update(extra)
    return env


class SimProcess:
    """A running ``asv sim``: ports, endpoints, its stderr; a context manager that stops it."""

    def __init__(self, proc: subprocess.Popen, *, api_port: int, gcs_port: int, zenoh_endpoint: str,
                 stderr_path: Path, state_dir: Path, speed: float, check_exit: bool = True):
        self.proc = proc
        self.api_port = api_port
        self.gcs_port = gcs_port
        self.zenoh_endpoint = zenoh_endpoint
        self.stderr_path = stderr_path
        self.state_dir = state_dir
        self.speed = speed
        self.check_exit = check_exit
        self.returncode: int | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def api_url(self) -> str:
        """MAVSDK-style URL a client listens on to talk to the API link."""
        return f"udpin://0.0.0.0:{self.api_port}"

    @property
    def gcs_url(self) -> str:
        return f"udpin://0.0.0.0:{self.gcs_port}"

    def stderr_text(self) -> str:
        try:
            return self.stderr_path.read_text(errors="replace")
        except OSError:
            return ""

    def _ready_field(self, pattern: str) -> int:
        import re
        m = re.search(pattern, self.stderr_text())
        if m is None:
            raise LaunchError("asv sim's ready line does not name its local ports")
        return int(m.group(1))

    @property
    def api_local_port(self) -> int:
        """The sim's own UDP port of the API link (where it receives; clients normally just reply)."""
        return self._ready_field(r"api->\S+ \(local (\d+)\)")

    @property
    def gcs_local_port(self) -> int:
        return self._ready_field(r"gcs->\S+ \(local (\d+)\)")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        """Signal the process, wait for it, kill it if it does not end; returns the exit code."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
                self.returncode = self.proc.returncode
                raise LaunchError(f"asv sim did not stop within {timeout_s} s of signal {sig}; killed.\n"
                                  f"stderr:\n{self.stderr_text()[-4000:]}") from None
        self.returncode = self.proc.returncode
        return self.returncode

    def __enter__(self) -> "SimProcess":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        rc = self.stop()
        if self.check_exit and exc_type is None and rc != 0:
            raise LaunchError(f"asv sim exited with {rc}; stderr:\n{self.stderr_text()[-4000:]}")


def sim_command(*, api_port: int, gcs_port: int, zenoh_endpoint: str, state_dir: Path, speed: float = 1.0,
                world: str | os.PathLike | None = None, camera: bool = False,
                extra_args: Sequence[str] = ()) -> list[str]:
    cmd = [sys.executable, "-m", "asv", "sim", "--api-port", str(api_port), "--gcs-port", str(gcs_port),
           "--speed", repr(float(speed)), "--zenoh-listen", zenoh_endpoint, "--state-dir", str(state_dir),
           "--camera" if camera else "--no-camera"]
    if world is not None:
        cmd += ["--world", str(world)]
    cmd += [str(a) for a in extra_args]
    return cmd


def start_sim(tmp_path: str | os.PathLike, *, speed: float = 1.0, world: str | os.PathLike | None = None,
              extra_args: Sequence[str] = (), camera: bool = False, check_exit: bool = True,
              state_name: str = "sim_state", ready_timeout_s: float = 60.0,
              env: dict | None = None, stderr_name: str | None = None) -> SimProcess:
    """Launch ``asv sim`` with free ports and wait until it says it is ready.

    Raises ``LaunchError`` with the sim's stderr if it exits or is not ready within
    ``ready_timeout_s`` (generous: the machine is shared).
    """
    tmp_path = Path(tmp_path)
    tmp_path.mkdir(parents=True, exist_ok=True)
    api_port, gcs_port = free_udp_port(), free_udp_port()
    while gcs_port == api_port:
        gcs_port = free_udp_port()
    zenoh_endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    state_dir = tmp_path / state_name
    n = 0
    if stderr_name is not None:
        stderr_path = tmp_path / stderr_name
    else:
        while (stderr_path := tmp_path / f"asv_sim_{api_port}_{n}.stderr").exists():
            n += 1
    cmd = sim_command(api_port=api_port, gcs_port=gcs_port, zenoh_endpoint=zenoh_endpoint,
                      state_dir=state_dir, speed=speed, world=world, camera=camera, extra_args=extra_args)
    full_env = child_env(env)
    err = open(stderr_path, "wb")
    try:
        proc = subprocess.Popen(cmd, cwd=str(tmp_path), stdin=subprocess.DEVNULL, stdout=err, stderr=err,
                                env=full_env)
    finally:
        err.close()
    sim = SimProcess(proc, api_port=api_port, gcs_port=gcs_port, zenoh_endpoint=zenoh_endpoint,
                     stderr_path=stderr_path, state_dir=state_dir, speed=speed, check_exit=check_exit)
    deadline = time.monotonic() + ready_timeout_s
    while True:
        text = sim.stderr_text()
        if READY_MARK in text:
            return sim
        if proc.poll() is not None:
            raise LaunchError(f"asv sim exited with {proc.returncode} before it was ready: {' '.join(cmd)}\n"
                                 f"stderr:\n{text[-4000:]}")
        if time.monotonic() > deadline:
            sim.check_exit = False
            try:
                sim.stop()
            finally:
                raise LaunchError(f"asv sim not ready within {ready_timeout_s} s\nstderr:\n{text[-4000:]}")
        time.sleep(0.05)
