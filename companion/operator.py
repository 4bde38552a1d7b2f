"""Operator commands: named verbs with typed arguments, offered as zenoh queryables ``asv/<id>/cmd/<verb>``.

Consumes: JSON payloads (an object of named fields, or a list of positional values in the verb's
argument order).  Produces: replies ``{"accepted": bool, "reason": str, ...}``; every command, accepted
or not, as an ``Event`` on the bus.  Arguments are validated before any handler runs: a missing,
unknown, mistyped, out-of-range or non-finite field is a rejection that names it, and nothing is sent
to the vehicle.

``Operator.register(verb, handler, args=(Arg(...), ...), doc=...)`` is the one call that adds a verb
(the executive adds pause, resume, mission upload, takeover/teleop/handback the same way);
``replace=True`` swaps an existing verb's handler (e.g. the executive routing ``goto`` through the
planner).  ``VehicleVerbs`` registers the basic verbs on a ``mavlink_bridge.System``: arm, disarm,
takeoff, goto (a direct offboard position hold at the target: the baseline until the Primitive
Supervisor flies planned trajectories), hold, land, rtl.  ``cmd/help`` lists the verbs and their arguments.
Mixed initiative / sliding autonomy in the seed: the operator's verbs are one input to the executive.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from typing import Any, Awaitable, Callable

from companion.bus import Bus, Event, OperatorCommand
from companion.clock import Clock
from asv_common.setpoint import TrajectorySetpoint
from mavlink_bridge import BridgeError, CommandError, CommandTimeout, OffboardError
from mavlink_bridge.types import LandedState
from mavlink_bridge.aio import cancel_and_wait


@dataclass(frozen=True, slots=True)
class Arg:
    """One argument of a verb.  ``kind``: float, int, str or bool.  ``aliases``: other accepted names."""

    name: str
    kind: type = float
    required: bool = True
    default: Any = None
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] | None = None
    aliases: tuple[str, ...] = ()
    doc: str = ""

    def describe(self) -> dict:
        d = {"name": self.name, "type": self.kind.__name__, "required": self.required, "doc": self.doc}
        if not self.required:
            d["default"] = self.default
        for k in ("min", "max", "choices"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.aliases:
            d["aliases"] = list(self.aliases)
        return d


@dataclass(frozen=True, slots=True)
class Reply:
    accepted: bool
    reason: str = ""
    data: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {**self.data, "accepted": self.accepted, "reason": self.reason}


def accepted(reason: str = "", /, **data) -> Reply:
    return Reply(True, reason, data)


def rejected(reason: str, /, **data) -> Reply:
    return Reply(False, reason, data)


Handler = Callable[..., Awaitable[Reply]]


@dataclass(frozen=True, slots=True)
class Verb:
    name: str
    handler: Handler
    args: tuple[Arg, ...]
    doc: str = ""


class ArgError(ValueError):
    pass


def _convert(arg: Arg, v: Any) -> Any:
    if arg.kind is bool:
        if not isinstance(v, bool):
            raise ArgError(f"field '{arg.name}' must be true or false, got {v!r}")
        return v
    if arg.kind in (float, int):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ArgError(f"field '{arg.name}' must be a number, got {v!r}")
        if not math.isfinite(v):
            raise ArgError(f"field '{arg.name}' must be finite, got {v!r}")
        if arg.kind is int:
            if float(v) != int(v):
                raise ArgError(f"field '{arg.name}' must be an integer, got {v!r}")
            v = int(v)
        else:
            v = float(v)
        if arg.min is not None and v < arg.min:
            raise ArgError(f"field '{arg.name}' = {v:g} is below the minimum {arg.min:g}")
        if arg.max is not None and v > arg.max:
            raise ArgError(f"field '{arg.name}' = {v:g} is above the maximum {arg.max:g}")
        return v
    if arg.kind is str:
        if not isinstance(v, str) or not v:
            raise ArgError(f"field '{arg.name}' must be a non-empty string, got {v!r}")
        if arg.choices is not None and v not in arg.choices:
            raise ArgError(f"field '{arg.name}' = {v!r} is not one of {list(arg.choices)}")
        return v
    return v   # other kinds (dict/list payloads, e.g. a mission) are passed through for the handler


def parse_args(args: tuple[Arg, ...], payload: Any) -> dict[str, Any]:
    """Validated keyword arguments from a JSON payload, or ``ArgError`` naming the field."""
    if payload is None:
        raise ArgError("payload is not valid JSON")
    if isinstance(payload, list):
        if len(payload) > len(args):
            raise ArgError(f"too many values: {len(payload)} given, at most {len(args)} "
                           f"({', '.join(a.name for a in args) or 'none'})")
        payload = {a.name: v for a, v in zip(args, payload)}
    if not isinstance(payload, dict):
        raise ArgError(f"payload must be a JSON object or list, got {type(payload).__name__}")
    names = {a.name: a for a in args}
    for a in args:
        for al in a.aliases:
            names[al] = a
    unknown = [k for k in payload if k not in names]
    if unknown:
        allowed = ", ".join(a.name for a in args) or "none"
        raise ArgError(f"unknown field '{unknown[0]}' (allowed: {allowed})")
    out: dict[str, Any] = {}
    for key, v in payload.items():
        a = names[key]
        if a.name in out:
            raise ArgError(f"field '{a.name}' given twice (as '{key}')")
        out[a.name] = _convert(a, v)
    for a in args:
        if a.name not in out:
            if a.required:
                raise ArgError(f"missing field '{a.name}'" + (f" ({a.doc})" if a.doc else ""))
            out[a.name] = a.default
    return out


class Operator:
    """The command registry and its zenoh queryables.  A component: ``await start(tg)`` / ``await stop()``."""

    def __init__(self, zenoh=None, *, clock: Clock, bus: Bus | None = None):
        self.zenoh = zenoh
        self.clock = clock
        self.bus = bus or Bus()
        self.verbs: dict[str, Verb] = {}
        self._started = False
        self.register("help", self._help, (), doc="list the verbs and their arguments")

    def register(self, verb: str, handler: Handler, args: tuple[Arg, ...] = (), *, doc: str = "",
                 replace: bool = False) -> None:
        """Add a verb: ``handler(**validated_args) -> Reply`` (async).  Offered at once if already started."""
        if not verb or not all(c.isalnum() or c in "_-" for c in verb):
            raise ValueError(f"verb must be a plain name (letters, digits, _ -), got {verb!r}")
        if verb in self.verbs and not replace:
            raise ValueError(f"verb {verb!r} is already registered (replace=True to swap its handler)")
        self.verbs[verb] = Verb(verb, handler, tuple(args), doc)
        if self._started and self.zenoh is not None:
            self._offer(verb)

    def _offer(self, verb: str) -> None:
        async def on_query(payload, _raw, verb=verb):
            return (await self.handle(verb, payload)).as_dict()

        self.zenoh.queryable(f"cmd/{verb}", on_query)

    async def handle(self, verb: str, payload: Any) -> Reply:
        """Validate and run one command (the zenoh path calls this; tests may call it directly)."""
        v = self.verbs.get(verb)
        if v is None:
            reply = rejected(f"unknown verb {verb!r} (known: {', '.join(sorted(self.verbs))})")
            self._record(verb, {}, reply)
            return reply
        try:
            kwargs = parse_args(v.args, payload)
        except ArgError as exc:
            reply = rejected(str(exc))
            self._record(verb, payload if isinstance(payload, dict) else {}, reply)
            return reply
        try:
            reply = await v.handler(**kwargs)
        except CommandError as exc:
            reply = rejected(f"vehicle refused: {exc}", result=exc.result_name)
        except CommandTimeout as exc:
            reply = rejected(f"vehicle did not answer: {exc}")
        except (OffboardError, ValueError) as exc:
            reply = rejected(str(exc))
        except BridgeError as exc:          # params, missions, link: a typed failure, said plainly
            reply = rejected(f"{type(exc).__name__}: {exc}")
        if not isinstance(reply, Reply):
            reply = rejected(f"internal error: handler for {verb!r} returned {type(reply).__name__}")
        self._record(verb, kwargs, reply)
        return reply

    def _record(self, verb: str, args: dict, reply: Reply) -> None:
        now = self.clock.now_s()
        self.bus.publish(OperatorCommand(verb, tuple(sorted(args.items())), now, reply.accepted, reply.reason))
        self.bus.publish(Event("operator_command", now, "operator",
                               {"verb": verb, "args": args, "accepted": reply.accepted, "reason": reply.reason}))

    async def _help(self) -> Reply:
        return accepted("verbs", verbs={n: {"doc": v.doc, "args": [a.describe() for a in v.args]}
                                        for n, v in sorted(self.verbs.items())})

    async def start(self, tg: asyncio.TaskGroup) -> None:
        self._started = True
        if self.zenoh is not None:
            for verb in self.verbs:
                self._offer(verb)

    async def stop(self) -> None:
        self._started = False


# ---------------------------------------------------------------------------------------------- vehicle verbs


class VehicleVerbs:
    """arm, disarm, takeoff, goto, hold, land, rtl on a ``mavlink_bridge.System``.  A component.

    ``goto`` holds an offboard position setpoint at the target (fed at the streamer's rate by this
    component: if this task stalls, the streamer's dead-man stops the stream and PX4's failsafe acts).
    """

    def __init__(self, operator: Operator, system, settings, *, clock: Clock, bus: Bus | None = None):
        self.op = operator
        self.system = system
        self.s = settings
        self.clock = clock
        self.bus = bus or operator.bus
        self.target: TrajectorySetpoint | None = None
        self._producer: asyncio.Task | None = None
        self._tg: asyncio.TaskGroup | None = None
        r = operator.register
        r("arm", self.arm, (), doc="arm the motors")
        r("disarm", self.disarm, (), doc="disarm (the vehicle refuses in flight)")
        r("takeoff", self.takeoff, (Arg("alt_m", required=False, default=None, min=0.5, max=100.0,
                                        aliases=("alt", "altitude_m"), doc="height above home, m"),),
          doc="arm if needed and take off")
        r("goto", self.goto, (Arg("north_m", aliases=("x", "n"), doc="local NED north, m"),
                              Arg("east_m", aliases=("y", "e"), doc="local NED east, m"),
                              Arg("down_m", aliases=("z", "d"), doc="local NED down, m (negative = up)"),
                              Arg("yaw_rad", required=False, default=None, min=-2 * math.pi, max=2 * math.pi,
                                  aliases=("yaw",), doc="heading, rad (default: keep the current one)")),
          doc="fly to a local NED position and hold there (offboard)")
        r("hold", self.hold, (), doc="stop and hold position (AUTO.LOITER)")
        r("land", self.land, (), doc="land where it is")
        r("rtl", self.rtl, (), doc="return to launch and land")

    async def start(self, tg: asyncio.TaskGroup) -> None:
        self._tg = tg

    async def stop(self) -> None:
        await self._stop_producer()

    # ------------------------------------------------------------------ helpers

    def _link_reason(self) -> str | None:
        st = self.system.state
        if not st.link_ok:
            return "no link to the autopilot"
        return None

    def _flying(self) -> bool:
        st = self.system.state
        if not st.armed:
            return False
        if st.landed_state in (LandedState.IN_AIR, LandedState.TAKING_OFF):
            return True
        return st.landed_state == LandedState.UNKNOWN and st.position_ned_m is not None and st.position_ned_m[2] < -0.3

    async def _stop_producer(self) -> None:
        task, self._producer = self._producer, None
        self.target = None
        await cancel_and_wait(task)

    async def _produce(self) -> None:
        streamer = self.system.offboard
        while True:
            if self.target is not None:
                streamer.feed(self.target)
            await self.clock.sleep(1.0 / streamer.rate_hz)

    # ------------------------------------------------------------------ verbs

    async def arm(self) -> Reply:
        if (why := self._link_reason()) is not None:
            return rejected(why)
        await self.system.action.arm()
        return accepted("armed")

    async def disarm(self) -> Reply:
        if (why := self._link_reason()) is not None:
            return rejected(why)
        if self._flying():
            return rejected("flying: land first")
        await self.system.action.disarm()
        return accepted("disarmed")

    async def takeoff(self, alt_m: float | None) -> Reply:
        if (why := self._link_reason()) is not None:
            return rejected(why)
        if self._flying():
            return rejected("already flying")
        alt = self.s.takeoff_alt_m if alt_m is None else alt_m
        if self.system.state.mode == "OFFBOARD":
            # PX4 keeps OFFBOARD after landing in it and refuses to arm until the mode changes
            await self._stop_producer()
            await self.system.offboard.stop()
            await self.system.action.hold()
        if not self.system.state.armed:
            await self.system.action.arm()
        await self.system.action.takeoff(alt)
        return accepted(f"taking off to {alt:g} m", alt_m=alt)

    async def goto(self, north_m: float, east_m: float, down_m: float, yaw_rad: float | None) -> Reply:
        if (why := self._link_reason()) is not None:
            return rejected(why)
        st = self.system.state
        if not self._flying():
            return rejected("not flying: take off first")
        if st.position_ned_m is None:
            return rejected("no position estimate")
        height = -down_m
        if height < self.s.min_goto_altitude_m:
            return rejected(f"target height {height:g} m is below the minimum {self.s.min_goto_altitude_m:g} m")
        if height > self.s.max_goto_altitude_m:
            return rejected(f"target height {height:g} m is above the maximum {self.s.max_goto_altitude_m:g} m")
        dist = math.dist(st.position_ned_m, (north_m, east_m, down_m))
        if dist > self.s.max_goto_distance_m:
            return rejected(f"target is {dist:.1f} m away, more than max_goto_distance_m {self.s.max_goto_distance_m:g}")
        yaw = st.yaw_rad if yaw_rad is None else yaw_rad
        sp = TrajectorySetpoint(self.clock.now_s(), position_ned_m=(north_m, east_m, down_m),
                                yaw_rad=math.nan if yaw is None else yaw)
        self.target = sp
        streamer = self.system.offboard
        streamer.feed(sp)
        if self._producer is None or self._producer.done():
            creator = self._tg.create_task if self._tg is not None else asyncio.get_running_loop().create_task
            self._producer = creator(self._produce(), name="operator-goto-producer")
        if not streamer.streaming or st.mode != "OFFBOARD":
            try:
                await streamer.start(set_mode=True)
            except Exception:
                await self._stop_producer()
                raise
        return accepted(f"going to ({north_m:g}, {east_m:g}, {down_m:g})", distance_m=round(dist, 3))

    async def _leave_offboard(self, action: Callable[[], Awaitable[Any]]) -> None:
        """Command the new mode first, then stop streaming (no window where PX4 sees offboard loss)."""
        await action()
        await self._stop_producer()
        await self.system.offboard.stop()

    async def hold(self) -> Reply:
        if (why := self._link_reason()) is not None:
            return rejected(why)
        await self._leave_offboard(self.system.action.hold)
        return accepted("holding")

    async def land(self) -> Reply:
        if (why := self._link_reason()) is not None:
            return rejected(why)
        await self._leave_offboard(self.system.action.land)
        return accepted("landing")

    async def rtl(self) -> Reply:
        if (why := self._link_reason()) is not None:
            return rejected(why)
        await self._leave_offboard(self.system.action.rtl)
        return accepted("returning to launch")
