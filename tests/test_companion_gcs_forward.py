"""Several links at once: ``asv companion --gcs udpout://...`` forwards the autopilot to a ground
station, and MAVSDK (a client nobody here wrote) on that link finds the PX4 autopilot, arms and disarms
it through the companion while the companion keeps its own view of the vehicle."""

from __future__ import annotations

import asyncio

import pytest

from tests.conftest import free_udp_port
from tests.simproc import start_sim
from tests.test_companion_process import operator_session, query, start_companion

pytest.importorskip("mavsdk", reason="the mavsdk package is a project dependency")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402


async def _until(pred, timeout_s: float) -> bool:
    end = asyncio.get_running_loop().time() + timeout_s
    while asyncio.get_running_loop().time() < end:
        if await pred():
            return True
        await asyncio.sleep(0.1)
    return False


@pytest.mark.scenario
def test_mavsdk_flies_through_the_companion_forward(tmp_path):
    gcs_port = free_udp_port()

    async def mavsdk_session(cp, s):
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await m.add_any_connection(f"udpin://0.0.0.0:{gcs_port}")
        system = await m.first_autopilot(timeout_s=20.0)
        assert system is not None, "MAVSDK found no autopilot behind the companion"
        tel, act = TelemetryAsync(system), ActionAsync(system)
        assert await _until(tel.health_all_ok, 20)
        await act.arm()
        assert await _until(tel.armed, 10)
        loop = asyncio.get_running_loop()
        status = await loop.run_in_executor(None, lambda: query(s, f"asv/{cp.vehicle_id}/status"))
        assert status["armed"]["armed"] is True          # the companion sees what MAVSDK did
        await act.disarm()

        async def disarmed():
            return not await tel.armed()

        assert await _until(disarmed, 10)

    with start_sim(tmp_path, speed=2.0, extra_args=("--vehicle", "kinematic")) as sim:
        with start_companion(tmp_path, sim.api_url, speed=2.0, extra=("--gcs", f"udpout://127.0.0.1:{gcs_port}")) as cp:
            with operator_session(cp.zenoh_endpoint) as s:
                asyncio.run(asyncio.wait_for(mavsdk_session(cp, s), 90))
            assert cp.stop() == 0
