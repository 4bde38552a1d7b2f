"""The zenoh interface over two real zenoh sessions (peer mode, explicit tcp endpoints on loopback):
JSON publications under asv/<id>/, command queryables replying accepted/rejected, the operator
registry (one call adds a verb), bad payloads rejected with the field named."""

from __future__ import annotations

import asyncio
import json
import math
import time

import pytest

from companion.bus import Bus, Event, OperatorCommand
from companion.clock import ManualClock
from companion.operator import Arg, Operator, accepted, parse_args, ArgError, rejected
from companion.zenoh_iface import Zenoh, query_json, to_json, zenoh_config
from tests.conftest import free_tcp_port


@pytest.fixture
def sessions():
    import zenoh

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    a = zenoh.open(zenoh_config("peer", listen=(ep,)))
    b = zenoh.open(zenoh_config("peer", connect=(ep,)))
    time.sleep(0.3)
    yield a, b
    b.close()
    a.close()


def test_to_json_refuses_nothing_and_never_emits_nan():
    out = json.loads(to_json({"x": math.nan, "y": [1.0, math.inf], "z": (1, 2)}))
    assert out == {"x": None, "y": [1.0, None], "z": [1, 2]}


def test_vehicle_id_is_checked():
    with pytest.raises(ValueError):
        Zenoh(object(), "a/b", loop=asyncio.new_event_loop())


def test_publish_and_queryable_between_two_sessions(sessions):
    a, b = sessions
    got = []
    b.declare_subscriber("asv/v7/telemetry/*",
                         lambda s: got.append((str(s.key_expr), json.loads(s.payload.to_bytes()))))

    async def main():
        z = Zenoh(a, "v7")
        calls = []

        async def handler(payload, raw):
            calls.append(payload)
            await asyncio.sleep(0.2)        # a slow decision does not block zenoh
            return {"accepted": True, "reason": "ok", "echo": payload}

        async def broken(payload, raw):
            raise RuntimeError("boom")

        z.queryable("cmd/echo", handler)
        z.queryable("cmd/broken", broken)
        await asyncio.sleep(0.3)
        z.publish("telemetry/pose", {"north_m": 1.5, "yaw_rad": math.nan})
        loop = asyncio.get_running_loop()
        r1, r2, r3 = await asyncio.gather(
            loop.run_in_executor(None, lambda: query_json(b, "asv/v7/cmd/echo", {"n": 1}, timeout_s=5)),
            loop.run_in_executor(None, lambda: query_json(b, "asv/v7/cmd/echo", {"n": 2}, timeout_s=5)),
            loop.run_in_executor(None, lambda: query_json(b, "asv/v7/cmd/broken", {}, timeout_s=5)))
        r4 = await loop.run_in_executor(None, lambda: query_json(b, "asv/v7/cmd/absent", {}, timeout_s=0.5))
        await asyncio.sleep(0.2)
        z.close()
        return r1, r2, r3, r4, calls

    r1, r2, r3, r4, calls = asyncio.run(main())
    assert r1 == {"accepted": True, "reason": "ok", "echo": {"n": 1}} and r2["echo"] == {"n": 2}
    assert r3["accepted"] is False and "boom" in r3["reason"]
    assert r4["accepted"] is False and "no reply" in r4["reason"]
    assert got == [("asv/v7/telemetry/pose", {"north_m": 1.5, "yaw_rad": None})]


def test_parse_args_names_the_field():
    args = (Arg("north_m", aliases=("x",)), Arg("yaw_rad", required=False, default=None, min=-7, max=7),
            Arg("profile", kind=str, required=False, default="cont1", choices=("cont1", "cont2")))
    assert parse_args(args, {"x": 1}) == {"north_m": 1.0, "yaw_rad": None, "profile": "cont1"}
    assert parse_args(args, [2, 0.5]) == {"north_m": 2.0, "yaw_rad": 0.5, "profile": "cont1"}
    for payload, word in [({}, "missing field 'north_m'"), ({"north_m": "a"}, "must be a number"),
                          ({"north_m": math.nan}, "finite"), ({"north_m": 1, "yaw_rad": 9}, "above the maximum"),
                          ({"north_m": 1, "extra": 0}, "unknown field 'extra'"), ({"north_m": True}, "number"),
                          ({"north_m": 1, "profile": "x"}, "not one of"), ([1, 2, "cont1", 4], "too many"),
                          (None, "not valid JSON"), ("text", "JSON object"), ({"north_m": 1, "x": 2}, "twice")]:
        with pytest.raises(ArgError, match=word):
            parse_args(args, payload)


def test_operator_register_one_call_and_events_on_bus(sessions):
    a, b = sessions
    bus = Bus()
    seen = []
    bus.subscribe(Event, seen.append)
    cmds = []
    bus.subscribe(OperatorCommand, cmds.append)

    async def main():
        z = Zenoh(a, "v8")
        op = Operator(z, clock=ManualClock(5.0), bus=bus)
        paused = []

        async def pause(reason: str):
            paused.append(reason)
            return accepted("paused", why=reason)

        await op.start(None)
        op.register("pause", pause, (Arg("reason", kind=str, required=False, default="operator"),),
                    doc="pause the mission")
        with pytest.raises(ValueError):
            op.register("pause", pause)
        op.register("resume", lambda: _const(rejected("nothing paused")))
        await asyncio.sleep(0.3)
        loop = asyncio.get_running_loop()
        q = lambda verb, p: loop.run_in_executor(None, lambda: query_json(b, f"asv/v8/cmd/{verb}", p, timeout_s=5))
        r1 = await q("pause", {"reason": "bird"})
        r2 = await q("pause", {"reason": 3})
        r3 = await q("resume", {})
        r4 = await q("help", {})
        z.close()
        return r1, r2, r3, r4, paused

    r1, r2, r3, r4, paused = asyncio.run(main())
    assert r1["accepted"] is True and r1["reason"] == "paused" and paused == ["bird"], r1
    assert r2["accepted"] is False and "field 'reason'" in r2["reason"]
    assert r3 == {"accepted": False, "reason": "nothing paused"}
    assert r4["verbs"]["pause"]["doc"] == "pause the mission"
    assert [(c.verb, c.accepted) for c in cmds] == [("pause", True), ("pause", False), ("resume", False),
                                                    ("help", True)]
    assert all(e.kind == "operator_command" and e.time_s == 5.0 for e in seen)


async def _const(v):
    return v
