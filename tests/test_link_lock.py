"""The companion's udpin autopilot link stays with the autopilot it connected to (issue 16): a stranger
that sends garbage and an autopilot heartbeat from system 77 to the companion's port gets nothing back,
the link stays with ``asv sim``, and the stranger is counted (telemetry ``link.foreign_packets`` and a
``foreign_packet`` event)."""

from __future__ import annotations

import json
import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from tests.simproc import start_sim  # noqa: E402
from tests.test_companion_process import operator_session, start_companion, wait_until  # noqa: E402


def test_stranger_on_the_udpin_port_gets_nothing_and_takes_nothing(tmp_path):
    with start_sim(tmp_path, speed=1.0, extra_args=("--vehicle", "kinematic")) as sim:
        with start_companion(tmp_path, f"udpin://127.0.0.1:{sim.api_port}") as cp:
            with operator_session(cp.zenoh_endpoint) as s:
                link: dict = {}
                sub = s.declare_subscriber(f"asv/{cp.vehicle_id}/telemetry/link",
                                           lambda smp: link.update(json.loads(smp.payload.to_bytes())))
                wait_until(lambda: link.get("ok") is True, 20, "link telemetry")
                stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                stranger.bind(("127.0.0.1", 0))
                stranger.settimeout(0.05)
                smav = mavlink.MAVLink(None, srcSystem=77, srcComponent=1)
                hb = smav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                           mavlink.MAV_STATE_STANDBY).pack(smav)
                back = 0
                t0 = time.monotonic()
                while time.monotonic() - t0 < 4.0:          # longer than the link timeout (3 s)
                    stranger.sendto(os.urandom(40), ("127.0.0.1", sim.api_port))
                    stranger.sendto(hb, ("127.0.0.1", sim.api_port))
                    try:
                        while True:
                            stranger.recvfrom(65536)
                            back += 1
                    except (socket.timeout, BlockingIOError):
                        pass
                stranger.close()
                wait_until(lambda: (link.get("foreign_packets") or 0) > 0, 10, "foreign packets counted")
                assert back == 0, f"the stranger got {back} datagrams of the companion's traffic"
                assert link["ok"] is True
                sub.undeclare()
            events = [json.loads(line) for line in (cp.run_dir / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    assert "foreign_packet" in kinds and "link_lost" not in kinds and "autopilot_moved" not in kinds
    connected = [e for e in events if e["kind"] == "connected"]
    assert connected and connected[0]["sysid"] == 1
