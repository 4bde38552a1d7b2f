"""Start a real PX4 SITL (SIH quadrotor) from ``../shared/px4-sitl`` for a test or a benchmark.

    with start_px4(tmp_path) as px4:                 # a free instance, locked for this caller
        system = await mavlink_bridge.System.connect(px4.api_url)
        ...
    # on exit: SIGTERM, a grace period, then SIGKILL of PX4's process group; the instance is released

What it does:
- runs ``run.sh WORK`` in a fresh folder under ``work_dir`` (a new folder is a factory-fresh vehicle:
  parameters, dataman and logs live there), with ``PX4_INSTANCE=N``; PX4's stdout and stderr go to
  ``px4.log`` in that folder (``Px4Sitl.log_text()``, ``log_tail()``);
- picks the instance: ``0..9`` (above 9 PX4 sends every instance's API link to 14549), 1 first and 0
  last (0 uses the default ports a person runs ``asv companion`` with).  An instance is taken when a lock
  file ``/tmp/asv-px4-instance-N.lock`` can be locked (``flock``: parallel pytest workers and two
  benchmark runs never share one; the lock goes with the process, even if it is killed) and every port
  of that instance is free: the ports PX4 binds (14580+N API, 18570+N GCS, 14280+N payload, 13030+N
  gimbal, 19450+N SIH display) and the ones it sends to that a client binds (14540+N API, 14550+N);
- is ready when PX4 printed "Ready for takeoff!" AND a HEARTBEAT from its autopilot component arrived
  on the API port (127.0.0.1:14540+N).  The listening socket is closed before the caller gets the
  instance, so the caller can bind the port (``udpin://127.0.0.1:14540+N``);
- PX4 gets SIGTERM if the launching process dies (``PR_SET_PDEATHSIG``), so a killed run leaves no
  real-time PX4 behind;
- typed errors: ``Px4SitlMissing`` (no ``run.sh`` / ``bin/px4`` in the SITL folder; tests skip on it),
  ``Px4SitlExited`` (PX4 ended before it was ready; the message ends with the tail of its log),
  ``Px4SitlTimeout`` (not ready in time), ``NoFreeInstance``.

Ports of instance N (``etc/init.d-posix/px4-rc.mavlink``): the API link sends from 14580+N to
127.0.0.1:14540+N; the GCS link binds 18570+N and sends to 127.0.0.1:14550 for EVERY instance (no
``-o`` in PX4's script), so a ground station reaches one instance by sending to its 18570+N first.
PX4's MAV_SYS_ID is N+1.  SIH runs in real time (no speed factor).

The shared SITL folder may hold PX4's module aliases (``bin/px4-param``, ...) as plain 3-byte files
``px4`` instead of symbolic links (a copy that did not keep links), and PX4's start-up script then fails
with "px4-param: Permission denied".  When that is so, the launcher puts a folder of real links to
``bin/px4`` at the end of PX4's ``PATH`` (the shell goes on past a file it cannot run), in the work
folder; the shared folder is never written.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Mapping

READY_MARK = "Ready for takeoff!"
INSTANCES = tuple(range(1, 10)) + (0,)
LOCK_DIR = Path("/tmp")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class Px4SitlError(Exception):
    """Base of the launcher's errors."""


class Px4SitlMissing(Px4SitlError):
    """The PX4 SITL folder (``run.sh``, ``bin/px4``) is not there."""


class Px4SitlExited(Px4SitlError):
    """PX4 ended before it was ready.  ``returncode`` and ``log_tail`` say how."""

    def __init__(self, message: str, returncode: int | None, log_tail: str):
        self.returncode = returncode
        self.log_tail = log_tail
        super().__init__(f"{message}\n--- tail of PX4's log ---\n{log_tail}")


class Px4SitlTimeout(Px4SitlError):
    """PX4 did not become ready within the timeout (no ready line, or no heartbeat on the API port)."""


class NoFreeInstance(Px4SitlError):
    """Every instance 0..9 is locked by another caller or has a port in use."""


def default_sitl_dir() -> Path:
    """``$ASV_PX4_SITL_DIR`` if set, else ``../shared/px4-sitl`` beside the project root."""
    env = os.environ.get("ASV_PX4_SITL_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "px4-sitl"


def check_sitl_dir(sitl_dir: str | os.PathLike | None = None) -> Path:
    """The SITL folder, checked: ``Px4SitlMissing`` names what is absent."""
    d = Path(sitl_dir) if sitl_dir is not None else default_sitl_dir()
    if not d.is_dir():
        raise Px4SitlMissing(f"PX4 SITL folder not found: {d} (expected ../shared/px4-sitl beside the "
                             f"project, or set ASV_PX4_SITL_DIR)")
    for rel in ("run.sh", "bin/px4", "etc/init.d-posix/rcS"):
        if not (d / rel).exists():
            raise Px4SitlMissing(f"PX4 SITL folder {d} has no {rel}")
    if not os.access(d / "bin" / "px4", os.X_OK):
        raise Px4SitlMissing(f"PX4 SITL binary {d / 'bin' / 'px4'} is not executable")
    return d


@dataclass(frozen=True, slots=True)
class Px4Ports:
    """UDP ports of one PX4 SITL instance (all on 127.0.0.1)."""

    instance: int
    api_port: int          # 14540+N: PX4 sends its API (onboard) link here; the companion listens here
    api_local_port: int    # 14580+N: PX4's own end of the API link
    gcs_port: int          # 14550: PX4's GCS link sends here (the same for every instance)
    gcs_local_port: int    # 18570+N: PX4's own end of the GCS link
    others: tuple[int, ...]  # payload, gimbal and SIH-display ports PX4 binds or sends to

    @staticmethod
    def of(instance: int) -> "Px4Ports":
        n = int(instance)
        if not 0 <= n <= 9:
            raise ValueError(f"PX4 instance must be 0..9, got {instance!r}")
        return Px4Ports(n, 14540 + n, 14580 + n, 14550, 18570 + n,
                        (14280 + n, 14030 + n, 13030 + n, 13280 + n, 19450 + n, 19410 + n))

    def to_check(self) -> tuple[int, ...]:
        """The ports that must be free for this instance to start and be reached."""
        return (self.api_port, self.api_local_port, self.gcs_local_port, 14550 + self.instance,
                14280 + self.instance, 13030 + self.instance, 19450 + self.instance)


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """The identity PX4 announced on its API link."""

    sysid: int
    compid: int
    mav_type: int          # 2 = quadrotor
    autopilot: int         # 12 = PX4
    mavlink_version: int   # 1 or 2 (the frame the heartbeat came in)


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _px4_server_running(instance: int) -> bool:
    """Whether a PX4 of this instance (ours or anyone's) holds PX4's own lock ``/tmp/px4_lock-N``."""
    path = Path(f"/tmp/px4_lock-{instance}")
    if not path.exists():
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


class InstanceLock:
    """An exclusive lock on one PX4 instance number (``/tmp/asv-px4-instance-N.lock``)."""

    def __init__(self, instance: int, lock_dir: Path = LOCK_DIR):
        self.instance = instance
        self.path = Path(lock_dir) / f"asv-px4-instance-{instance}.lock"
        self._fd: int | None = None

    def try_acquire(self) -> bool:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return True

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)


def claim_instance(instance: int | None = None, *, lock_dir: Path = LOCK_DIR) -> InstanceLock:
    """Lock ``instance`` (or the first free one of ``INSTANCES``); ``NoFreeInstance`` if none is."""
    candidates = INSTANCES if instance is None else (int(instance),)
    why = []
    for n in candidates:
        ports = Px4Ports.of(n)
        lock = InstanceLock(n, lock_dir)
        if not lock.try_acquire():
            why.append(f"{n}: locked by another run")
            continue
        busy = [p for p in ports.to_check() if not _udp_free(p)]
        if busy or _px4_server_running(n):
            lock.release()
            why.append(f"{n}: " + (f"ports in use {busy}" if busy else "a PX4 of this instance is running"))
            continue
        return lock
    raise NoFreeInstance("no free PX4 SITL instance (" + "; ".join(why) + ")")


def _alias_shim(sitl_dir: Path, into: Path) -> Path | None:
    """A folder of real links to ``bin/px4`` when the SITL's ``bin/px4-*`` aliases cannot be run."""
    names = sorted(p.name for p in (sitl_dir / "bin").glob("px4-*") if p.name != "px4-alias.sh")
    broken = [n for n in names if not os.access(sitl_dir / "bin" / n, os.X_OK)]
    if not broken:
        return None
    shim = into / ".px4-aliases"
    shim.mkdir(parents=True, exist_ok=True)
    target = (sitl_dir / "bin" / "px4").resolve()
    for n in broken:
        link = shim / n
        if not link.is_symlink():
            link.symlink_to(target)
    return shim


class Px4Sitl:
    """A running PX4 SITL: its ports, work folder and log; ``stop()`` ends it."""

    def __init__(self, proc: subprocess.Popen, *, ports: Px4Ports, work_dir: Path, log_path: Path,
                 lock: InstanceLock, stop_grace_s: float):
        self.proc = proc
        self.ports = ports
        self.work_dir = work_dir
        self.log_path = log_path
        self.heartbeat: Heartbeat | None = None
        self.ready_after_s: float | None = None     # wall seconds from start to ready
        self.returncode: int | None = None
        self._lock = lock
        self._stop_grace_s = stop_grace_s

    @property
    def instance(self) -> int:
        return self.ports.instance

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def api_port(self) -> int:
        return self.ports.api_port

    @property
    def api_url(self) -> str:
        """The link URL a companion opens to fly this PX4 (``asv companion --autopilot``)."""
        return f"udpin://127.0.0.1:{self.ports.api_port}"

    @property
    def sysid(self) -> int:
        return self.ports.instance + 1

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_text(self) -> str:
        try:
            return _ANSI.sub("", self.log_path.read_text(errors="replace"))
        except OSError:
            return ""

    def log_tail(self, lines: int = 40) -> str:
        return "\n".join(self.log_text().splitlines()[-lines:])

    def stop(self) -> int | None:
        """SIGTERM to PX4, then SIGKILL to its process group after the grace period; releases the instance."""
        try:
            if self.proc.poll() is None:
                try:
                    self.proc.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
                try:
                    self.proc.wait(timeout=self._stop_grace_s)
                except subprocess.TimeoutExpired:
                    pass
            # PX4 may leave children of its start-up script (px4-* clients): end the whole group
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            if self.proc.poll() is None:
                self.proc.wait(timeout=5)
            self.returncode = self.proc.returncode
            return self.returncode
        finally:
            self._lock.release()

    def __enter__(self) -> "Px4Sitl":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the launching process dies (Linux PR_SET_PDEATHSIG), so a
    killed test run or benchmark never leaves a real-time PX4 running."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def _fresh_dir(parent: Path, instance: int) -> Path:
    parent.mkdir(parents=True, exist_ok=True)
    k = 0
    while (d := parent / f"px4-i{instance}-{k}").exists():
        k += 1
    d.mkdir()
    return d


def _parse_heartbeat(data: bytes, parser) -> Heartbeat | None:
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception:  # noqa: BLE001 - garbage on the port is not a heartbeat; keep listening
        return None
    for m in msgs:
        if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.autopilot == 12:
            version = 2 if m.get_msgbuf()[:1] == b"\xfd" else 1
            return Heartbeat(m.get_srcSystem(), m.get_srcComponent(), m.type, m.autopilot, version)
    return None


def launch_px4(work_dir: str | os.PathLike, instance: int | None = None, *,
               sitl_dir: str | os.PathLike | None = None, ready_timeout_s: float = 60.0,
               stop_grace_s: float = 10.0, env: Mapping[str, str] | None = None) -> Px4Sitl:
    """Start PX4 and wait until it is ready; the caller must ``stop()`` it (``start_px4`` does)."""
    sitl = check_sitl_dir(sitl_dir)
    lock = claim_instance(instance)
    try:
        ports = Px4Ports.of(lock.instance)
        folder = _fresh_dir(Path(work_dir), ports.instance)
        state = folder / "state"
        log_path = folder / "px4.log"
        full_env = dict(os.environ)
        if env:
            full_env.update(env)
        full_env["PX4_INSTANCE"] = str(ports.instance)
        shim = _alias_shim(sitl, folder)
        if shim is not None:
            full_env["PATH"] = full_env.get("PATH", "/usr/bin:/bin") + os.pathsep + str(shim)
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink.dialects.v20 import common as mavlink
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(("127.0.0.1", ports.api_port))
        except OSError as exc:
            sock.close()
            raise NoFreeInstance(f"PX4 instance {ports.instance}: API port {ports.api_port} taken: {exc}") from None
        try:
            log = open(log_path, "wb")
            try:
                t0 = time.monotonic()
                proc = subprocess.Popen(["/bin/bash", str(sitl / "run.sh"), str(state)], cwd=str(folder),
                                        stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                        env=full_env, start_new_session=True, preexec_fn=_die_with_parent)
            finally:
                log.close()
            px4 = Px4Sitl(proc, ports=ports, work_dir=state, log_path=log_path, lock=lock,
                          stop_grace_s=stop_grace_s)
            try:
                _wait_ready(px4, sock, parser, t0, ready_timeout_s)
            except BaseException:
                px4.stop()
                raise
        finally:
            sock.close()
        return px4
    except BaseException:
        lock.release()
        raise


def _wait_ready(px4: Px4Sitl, sock: socket.socket, parser, t0: float, timeout_s: float) -> None:
    sock.settimeout(0.1)
    printed_ready = False
    deadline = t0 + timeout_s
    while True:
        try:
            data = sock.recv(65536)
        except (socket.timeout, BlockingIOError):
            data = b""
        except OSError:
            data = b""
        if data and px4.heartbeat is None:
            px4.heartbeat = _parse_heartbeat(data, parser)
        if not printed_ready and READY_MARK in px4.log_text():
            printed_ready = True
        if printed_ready and px4.heartbeat is not None:
            px4.ready_after_s = time.monotonic() - t0
            return
        rc = px4.proc.poll()
        if rc is not None:
            raise Px4SitlExited(f"PX4 SITL (instance {px4.instance}) exited with {rc} before it was ready",
                                rc, px4.log_tail())
        if time.monotonic() > deadline:
            missing = [w for w, ok in (("its ready line", printed_ready),
                                       (f"a heartbeat on UDP {px4.api_port}", px4.heartbeat is not None)) if not ok]
            raise Px4SitlTimeout(f"PX4 SITL (instance {px4.instance}) not ready within {timeout_s:g} s: still "
                                 f"waiting for {' and '.join(missing)}\n--- tail of PX4's log ---\n{px4.log_tail()}")


@contextlib.contextmanager
def start_px4(work_dir: str | os.PathLike, instance: int | None = None, *,
              sitl_dir: str | os.PathLike | None = None, ready_timeout_s: float = 60.0,
              stop_grace_s: float = 10.0, env: Mapping[str, str] | None = None) -> Iterator[Px4Sitl]:
    """A ready PX4 SITL for the ``with`` block, stopped at its end (see the module docstring)."""
    px4 = launch_px4(work_dir, instance, sitl_dir=sitl_dir, ready_timeout_s=ready_timeout_s,
                     stop_grace_s=stop_grace_s, env=env)
    try:
        yield px4
    finally:
        px4.stop()


__all__ = ["Heartbeat", "InstanceLock", "NoFreeInstance", "Px4Ports", "Px4Sitl", "Px4SitlError",
           "Px4SitlExited", "Px4SitlMissing", "Px4SitlTimeout", "READY_MARK", "check_sitl_dir",
           "claim_instance", "default_sitl_dir", "launch_px4", "start_px4"]
