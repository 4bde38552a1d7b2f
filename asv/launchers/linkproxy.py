"""A bad link between an autopilot and a companion, on purpose: a UDP proxy with loss, duplication,
reordering, delay, jitter, loss bursts and blackouts, seeded.

What it is for: tests and ``asv demo --link SPEC`` put it between ``asv sim`` and ``asv companion``,
the way MAVSDK's lossy-link tests and netem do, so that "the mission completes over a 20 % loss link"
is something that is run, not assumed.

Consumes: a spec string ``"loss=0.2,jitter_ms=100"`` (``parse_link_spec``; a bad key or value is a
``LinkSpecError`` that names it), the port the autopilot sends to (the proxy binds it) and the port the
companion listens on (the proxy sends there from an ephemeral port and takes the replies).
Produces: forwarded datagrams, both ways, each direction with its own seeded model, and statistics
per direction (``ProxyStats``: received, delivered, lost by cause, duplicated, reordered).

The model (``LinkModel``, pure: the caller gives the time and the RNG seed) decides each datagram's fate:
in a blackout it is lost; in a loss burst it is lost; else lost with probability ``loss``; else sent
after ``delay_ms`` + uniform(0, ``jitter_ms``) (jitter alone reorders, as on a real radio), held back
``reorder_ms`` more with probability ``reorder``, and sent twice with probability ``dup``.

Spec keys (all optional, at least one):
    loss          0..1    probability a datagram is lost
    dup           0..1    probability a delivered datagram is delivered twice
    reorder       0..1    probability a datagram is held back reorder_ms (later ones overtake it)
    reorder_ms    0..5000 (default 30)
    delay_ms      0..10000 fixed one-way delay
    jitter_ms     0..10000 extra uniform delay
    burst         0..1    probability a loss burst starts at a datagram
    burst_len     1..10000 datagrams lost in a burst (default 10)
    blackout_s    0..3600 length of a blackout (nothing passes either way)
    blackout_at_s 0..86400 when the first blackout starts, seconds after the proxy starts (default 10)
    blackout_every_s 0..86400 period of blackouts (0: only one)
    seed          integer (default 1)

Run on its own: ``python -m asv.launchers.linkproxy --listen 14540 --to 14541 --spec loss=0.2``.
"""

from __future__ import annotations

import argparse
import heapq
import math
import random
import selectors
import socket
import sys
import threading
import time
from dataclasses import asdict, dataclass, field


class LinkSpecError(ValueError):
    """A link spec that cannot be used; the message names the key and what is allowed."""


#: key -> (default, min, max, is_int)
_KEYS: dict[str, tuple[float, float, float, bool]] = {
    "loss": (0.0, 0.0, 1.0, False),
    "dup": (0.0, 0.0, 1.0, False),
    "reorder": (0.0, 0.0, 1.0, False),
    "reorder_ms": (30.0, 0.0, 5000.0, False),
    "delay_ms": (0.0, 0.0, 10000.0, False),
    "jitter_ms": (0.0, 0.0, 10000.0, False),
    "burst": (0.0, 0.0, 1.0, False),
    "burst_len": (10, 1, 10000, True),
    "blackout_s": (0.0, 0.0, 3600.0, False),
    "blackout_at_s": (10.0, 0.0, 86400.0, False),
    "blackout_every_s": (0.0, 0.0, 86400.0, False),
    "seed": (1, 0, 2**31 - 1, True),
}


@dataclass(frozen=True, slots=True)
class LinkSpec:
    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    reorder_ms: float = 30.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    burst: float = 0.0
    burst_len: int = 10
    blackout_s: float = 0.0
    blackout_at_s: float = 10.0
    blackout_every_s: float = 0.0
    seed: int = 1

    def __str__(self) -> str:
        d = asdict(self)
        return ",".join(f"{k}={d[k]:g}" for k in _KEYS if d[k] != _KEYS[k][0] or k == "seed")


def parse_link_spec(text: str) -> LinkSpec:
    """``"loss=0.2,jitter_ms=100"`` -> ``LinkSpec``; ``LinkSpecError`` names what is wrong."""
    if not isinstance(text, str) or not text.strip():
        raise LinkSpecError(f"link spec: empty (give KEY=VALUE[,KEY=VALUE...], keys: {', '.join(_KEYS)})")
    if len(text) > 1000:
        raise LinkSpecError(f"link spec: {len(text)} characters is too long")
    values: dict[str, float] = {}
    for item in text.split(","):
        item = item.strip()
        key, eq, val = item.partition("=")
        key = key.strip()
        if not eq:
            raise LinkSpecError(f"link spec: {item[:40]!r} is not KEY=VALUE (keys: {', '.join(_KEYS)})")
        if key not in _KEYS:
            raise LinkSpecError(f"link spec: unknown key {key[:40]!r} (keys: {', '.join(_KEYS)})")
        if key in values:
            raise LinkSpecError(f"link spec: {key} given twice")
        _default, lo, hi, is_int = _KEYS[key]
        try:
            v = int(val) if is_int else float(val)
        except ValueError:
            raise LinkSpecError(f"link spec: {key}={val[:40]!r} is not {'an integer' if is_int else 'a number'}") \
                from None
        if not math.isfinite(v) or not lo <= v <= hi:
            raise LinkSpecError(f"link spec: {key}={val[:40]} must be within {lo:g} .. {hi:g}")
        values[key] = v
    if values.get("loss", 0.0) >= 1.0:
        raise LinkSpecError("link spec: loss=1 lets nothing through (use a blackout for a dead link)")
    return LinkSpec(**values)


@dataclass
class ProxyStats:
    received: int = 0
    delivered: int = 0            # datagrams sent on (a duplicate counts twice)
    lost_random: int = 0
    lost_burst: int = 0
    lost_blackout: int = 0
    duplicated: int = 0
    reordered: int = 0
    delay_sum_s: float = 0.0

    @property
    def lost(self) -> int:
        return self.lost_random + self.lost_burst + self.lost_blackout

    def as_dict(self) -> dict:
        d = asdict(self)
        d["lost"] = self.lost
        d["mean_delay_ms"] = round(1000 * self.delay_sum_s / max(1, self.delivered), 3)
        del d["delay_sum_s"]
        return d


@dataclass
class LinkModel:
    """One direction's fate of each datagram (pure: the caller passes the time since start)."""

    spec: LinkSpec
    seed: int
    stats: ProxyStats = field(default_factory=ProxyStats)

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)
        self._burst_left = 0
        self.manual_blackout: tuple[float, float] | None = None    # (start, end) s, set by LinkProxy.blackout

    def in_blackout(self, t_s: float) -> bool:
        s = self.spec
        mb = self.manual_blackout
        if mb is not None and mb[0] <= t_s < mb[1]:
            return True
        if s.blackout_s <= 0 or t_s < s.blackout_at_s:
            return False
        since = t_s - s.blackout_at_s
        if s.blackout_every_s > 0:
            since %= s.blackout_every_s
        return since < s.blackout_s

    def fate(self, t_s: float) -> list[float]:
        """Delays (s) of the copies to send of a datagram that arrives at ``t_s``; [] = lost."""
        s, r, st = self.spec, self.rng, self.stats
        st.received += 1
        if self.in_blackout(t_s):
            st.lost_blackout += 1
            return []
        if self._burst_left > 0:
            self._burst_left -= 1
            st.lost_burst += 1
            return []
        if s.burst > 0 and r.random() < s.burst:
            self._burst_left = s.burst_len - 1
            st.lost_burst += 1
            return []
        if s.loss > 0 and r.random() < s.loss:
            st.lost_random += 1
            return []
        copies = 2 if s.dup > 0 and r.random() < s.dup else 1
        out = []
        for i in range(copies):
            d = (s.delay_ms + (r.uniform(0.0, s.jitter_ms) if s.jitter_ms > 0 else 0.0)) / 1000.0
            if i == 0 and s.reorder > 0 and r.random() < s.reorder:
                d += s.reorder_ms / 1000.0
                st.reordered += 1
            out.append(d)
        if copies == 2:
            st.duplicated += 1
        st.delivered += copies
        st.delay_sum_s += sum(out)
        return out


class LinkProxy:
    """``LinkProxy(spec, listen_port, to_port).start()``: the autopilot sends to ``listen_port`` (bound
    here); the companion listens on ``to_port``.  A thread moves the datagrams; ``stop()`` ends it."""

    def __init__(self, spec: LinkSpec, listen_port: int, to_port: int, *, host: str = "127.0.0.1",
                 clock=time.monotonic):
        self.spec = spec
        self.clock = clock
        self.up = LinkModel(spec, spec.seed)          # autopilot -> companion
        self.down = LinkModel(spec, spec.seed + 1)    # companion -> autopilot
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # faces the autopilot
        self.a.bind((host, listen_port))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # faces the companion
        self.b.bind((host, 0))
        for s in (self.a, self.b):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.setblocking(False)
        self.to = (host, to_port)
        self.autopilot: tuple[str, int] | None = None
        self._queue: list = []
        self._n = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = clock()

    @property
    def companion_side_port(self) -> int:
        return self.b.getsockname()[1]

    def start(self) -> "LinkProxy":
        self.t0 = self.clock()
        self._thread = threading.Thread(target=self._run, name="linkproxy", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self.a.close()
        self.b.close()

    def __enter__(self) -> "LinkProxy":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def blackout(self, duration_s: float) -> None:
        """Let nothing through either way for ``duration_s`` from now (tests: a link cut at a chosen moment)."""
        t = self.clock() - self.t0
        self.up.manual_blackout = self.down.manual_blackout = (t, t + max(0.0, float(duration_s)))

    def stats(self) -> dict:
        return {"spec": str(self.spec), "autopilot_to_companion": self.up.stats.as_dict(),
                "companion_to_autopilot": self.down.stats.as_dict()}

    def _take(self, now: float, sock: socket.socket, model: LinkModel, out_sock: socket.socket, up: bool) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:        # ICMP port unreachable from a peer not up yet
                continue
            if up:
                self.autopilot = addr
                dest = self.to
            else:
                if self.autopilot is None:
                    continue
                dest = self.autopilot
            for d in model.fate(now - self.t0):
                self._n += 1
                heapq.heappush(self._queue, (now + d, self._n, out_sock, dest, data))

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.a, selectors.EVENT_READ, (self.up, self.b, True))
        sel.register(self.b, selectors.EVENT_READ, (self.down, self.a, False))
        try:
            while not self._stop.is_set():
                now = self.clock()
                while self._queue and self._queue[0][0] <= now:
                    _due, _n, out_sock, dest, data = heapq.heappop(self._queue)
                    try:
                        out_sock.sendto(data, dest)
                    except OSError:
                        pass
                timeout = 0.05 if not self._queue else max(0.0, min(0.05, self._queue[0][0] - now))
                for key, _ev in sel.select(timeout):
                    model, out_sock, up = key.data
                    self._take(self.clock(), key.fileobj, model, out_sock, up)
        finally:
            sel.close()


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="python -m asv.launchers.linkproxy", description=__doc__.split("\n")[0])
    p.add_argument("--listen", type=int, required=True, help="port the autopilot sends to (bound here)")
    p.add_argument("--to", type=int, required=True, help="port the companion listens on")
    p.add_argument("--spec", required=True, help="e.g. loss=0.2,jitter_ms=100")
    args = p.parse_args(argv)
    try:
        spec = parse_link_spec(args.spec)
    except LinkSpecError as exc:
        print(f"linkproxy: {exc}", file=sys.stderr)
        return 2
    try:
        proxy = LinkProxy(spec, args.listen, args.to).start()
    except OSError as exc:
        print(f"linkproxy: port {args.listen}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"linkproxy: {spec}: 127.0.0.1:{args.listen} <-> 127.0.0.1:{args.to}", file=sys.stderr, flush=True)
    try:
        while True:
            time.sleep(5)
            print(f"linkproxy: {proxy.stats()}", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        proxy.stop()
    return 0


__all__ = ["LinkModel", "LinkProxy", "LinkSpec", "LinkSpecError", "ProxyStats", "parse_link_spec"]


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
