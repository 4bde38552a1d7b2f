"""A lossy link (packets dropped, duplicated and reordered on purpose, seeded) between the bridge and the in-test
responder (a test double): mission upload/download, parameters and commands still complete, nothing is
lost or executed twice; commands addressed to the companion itself are answered, never ignored."""

from __future__ import annotations

import asyncio
import random
import socket
import threading

from mavlink_bridge import MissionItem, System
from mavlink_bridge.responder import Responder
from asv_common.mavlink import mavlink
from tests.conftest import free_udp_port


class LossyProxy:
    """responder -> [port] -> bridge and back, dropping ``drop``, duplicating ``dup`` and swapping
    ``reorder`` of the packets with the next one."""

    def __init__(self, bridge_port: int, *, drop: float, dup: float, reorder: float = 0.0, seed: int = 7):
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind(("127.0.0.1", 0))
        self.port = self.a.getsockname()[1]
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        self.bridge = ("127.0.0.1", bridge_port)
        self.peer = None
        self.drop, self.dup, self.reorder = drop, dup, reorder
        self.held = {True: None, False: None}
        self.reordered = 0
        self.rng = random.Random(seed)
        self.lock = threading.Lock()
        self.dropped = self.duplicated = 0
        self._stop = threading.Event()
        for s in (self.a, self.b):
            s.settimeout(0.05)
        self.threads = [threading.Thread(target=self._pump, args=(self.a, True), daemon=True),
                        threading.Thread(target=self._pump, args=(self.b, False), daemon=True)]

    def _pump(self, sock, from_vehicle: bool) -> None:
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            if from_vehicle:
                self.peer = addr
            with self.lock:
                r, d, o = self.rng.random(), self.rng.random(), self.rng.random()
            if r < self.drop:
                self.dropped += 1
                continue
            if o < self.reorder and self.held[from_vehicle] is None:
                self.held[from_vehicle] = data          # goes out after the next packet
                continue
            out = [data] * (2 if d < self.dup else 1)
            self.duplicated += len(out) - 1
            if self.held[from_vehicle] is not None:
                out.append(self.held[from_vehicle])
                self.held[from_vehicle] = None
                self.reordered += 1
            for pkt in out:
                try:
                    if from_vehicle:
                        self.b.sendto(pkt, self.bridge)
                    elif self.peer is not None:
                        self.a.sendto(pkt, self.peer)
                except OSError:
                    pass

    def __enter__(self):
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        for t in self.threads:
            t.join(2)
        self.a.close()
        self.b.close()


def test_mission_params_and_commands_survive_a_lossy_link():
    bridge_port = free_udp_port()

    async def main():
        with (LossyProxy(bridge_port, drop=0.15, dup=0.1, reorder=0.1) as proxy,
              Responder(proxy.port, heartbeat_hz=10) as r):
            s = await System.connect(f"udpin://127.0.0.1:{bridge_port}", timeout_s=10, command_retries=8)
            s.mission.retries = s.params.retries = 12
            s.mission.timeout_s = s.params.timeout_s = 0.3     # loopback: a lost packet is known lost fast
            try:
                items = [MissionItem.waypoint(i, 47.39 + i * 1e-4, 8.54 - i * 1e-4, 3.0 + i) for i in range(12)]
                await s.mission.upload(items)
                assert [(m.seq, m.x, m.y, m.z) for m in r.mission] == [(i.seq, i.x, i.y, i.z) for i in items]
                back = await s.mission.download()
                assert [(i.x, i.y, i.z) for i in back] == [(i.x, i.y, i.z) for i in items]
                assert await s.params.set("NAV_DLL_ACT", 3) == 3
                assert await s.params.get("NAV_DLL_ACT") == 3
                await s.action.arm()
                await s.action.set_mode("POSCTL")
                assert r.armed and r.custom_mode == (3 << 16)
                await s.mission.clear()
                assert r.mission == []
                # link health sees the loss from the autopilot's sequence numbers (15 % dropped)
                assert 0.05 < s.link_health.loss_fraction < 0.3
            finally:
                await s.close()
            return proxy.dropped, proxy.duplicated, proxy.reordered

    dropped, duplicated, reordered = asyncio.run(asyncio.wait_for(main(), 90))
    assert dropped > 10 and duplicated > 5 and reordered > 5     # the link really was that bad


def test_commands_to_the_companion_are_answered():
    port = free_udp_port()

    async def main():
        with Responder(port) as r:
            s = await System.connect(f"udpin://127.0.0.1:{port}", timeout_s=5)
            try:
                acks = []
                r_mav = r.mav
                r._on_command_ack = lambda m: acks.append(m)          # the responder records our ACKs
                for cmd, p1 in ((mavlink.MAV_CMD_REQUEST_MESSAGE, 300), (mavlink.MAV_CMD_REQUEST_MESSAGE, 0),
                                (mavlink.MAV_CMD_DO_SET_SERVO, 1)):
                    r_mav.send(r_mav.command_long_encode(245, 191, cmd, 0, p1, 0, 0, 0, 0, 0, 0))
                    await asyncio.sleep(0.2)
                return [(a.command, a.result) for a in acks]
            finally:
                await s.close()

    got = asyncio.run(asyncio.wait_for(main(), 30))
    assert got == [(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_RESULT_UNSUPPORTED),   # PROTOCOL_VERSION
                   (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_RESULT_ACCEPTED),      # HEARTBEAT
                   (mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_RESULT_UNSUPPORTED)]
