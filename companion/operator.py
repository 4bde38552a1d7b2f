"""Operator commands: named verbs with typed arguments, offered as zenoh queryables ``asv/<id>/cmd/<verb>``.

Consumes: JSON payloads (an object of named fields, or a list of positional values in the verb's
argument order).  Produces: replies ``{"accepted": bool, "reason": str, ...}``; every command, accepted
or not, as an ``Event`` on the bus.  Arguments are validated before any handler runs: a missing,
unknown, mistyped, out-of-range or non-finite field is a rejection that names it, and nothing is sent
to the vehicle.

``Operator.register(verb, handler, args=(Arg(...), ...), doc=...)`` is the one call that adds a verb
(the executive adds pause, resume, mission upload, takeover/teleop/handback the same way);
``replace=True`` swaps an existing verb's handler.  ``VehicleVerbs`` registers the basic verbs on a
``mavlink_bridge.System``: arm, disarm, takeoff, goto (planned, through the Primitive Supervisor), hold,
land, rtl.  ``cmd/help`` lists the verbs and their arguments.
Mixed initiative / sliding autonomy in the seed: the operator's verbs are one input to the executive.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field
from typing import Any, Awaitable, Callable

from companion.bus import Bus, Event, OperatorCommand
from companion.clock import Clock
from mavlink_bridge import BridgeError, CommandError, CommandTimeout, OffboardError
from mavlink_bridge.types import LandedState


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
    """The command registry and its zenoh queryables.  A component: ``await start(tg)`` / ``await stop()``.

    With ``access`` (``companion.security.Access``) the queryables are ``asv/<id>/cmd/*`` for this machine's
    anonymous peers, or ``asv/<id>/cmd/*/@<user>`` per user when authentication is on (zenoh's access control lets
    each user query only her own); the verb and the sender come from the key, the sender's role must allow the
    verb, and the payload is parsed off the event loop within ``limits`` (size, depth, no duplicate keys)."""

    def __init__(self, zenoh=None, *, clock: Clock, bus: Bus | None = None, access=None, limits=None):
        from companion.config import SecuritySettings
        from companion.security import Access
        self.zenoh = zenoh
        self.clock = clock
        self.bus = bus or Bus()
        self.access = access or Access(False, {}, {}, "operator", None)
        self.limits = limits or SecuritySettings()
        self.verbs: dict[str, Verb] = {}
        self._started = False
        self.refused = 0
        self.register("help", self._help, (), doc="list the verbs and their arguments")
        self.register("who", self._who, (), doc="who you are to the companion (user and role)")

    def register(self, verb: str, handler: Handler, args: tuple[Arg, ...] = (), *, doc: str = "",
                 replace: bool = False) -> None:
        """Add a verb: ``handler(**validated_args) -> Reply`` (async).  Offered at once if already started."""
        if not verb or not all(c.isalnum() or c in "_-" for c in verb):
            raise ValueError(f"verb must be a plain name (letters, digits, _ -), got {verb!r}")
        if verb in self.verbs and not replace:
            raise ValueError(f"verb {verb!r} is already registered (replace=True to swap its handler)")
        self.verbs[verb] = Verb(verb, handler, tuple(args), doc)

    def command_keys(self) -> list[str]:
        """The key expressions the commands are offered on."""
        prefix = self.zenoh.prefix if self.zenoh is not None else "asv/<id>"
        if not self.access.authenticated:
            return [f"{prefix}/cmd/*"]
        return [f"{prefix}/cmd/*/@{u}" for u, r in sorted(self.access.roles.items()) if r not in ("sensor", "vehicle")]

    async def handle_key(self, key: str, raw: bytes) -> Reply:
        """One command from zenoh: identity from the key, the role's right to the verb, the payload parsed
        off the event loop within the limits, then ``handle``."""
        import asyncio as _asyncio

        from companion.security import CommandKeyError, PayloadError, allowed, excerpt, identify, parse_payload
        prefix = self.zenoh.prefix if self.zenoh is not None else ""
        try:
            ident = identify(key, prefix, self.access)
        except CommandKeyError as exc:
            return self._refuse("?", "?", "?", str(exc))
        if ident.verb not in self.verbs:
            return self._refuse(ident.verb, ident.user, ident.role,
                                f"unknown verb {excerpt(ident.verb, 40)} (known: {', '.join(sorted(self.verbs))})")
        if not allowed(ident.role, ident.verb):
            from companion.security import VERB_ROLE
            return self._refuse(ident.verb, ident.user, ident.role,
                                f"{ident.user} ({ident.role}) may not {ident.verb}: it needs the "
                                f"{VERB_ROLE.get(ident.verb, 'operator')} role")
        try:
            payload = await _asyncio.to_thread(parse_payload, raw, max_bytes=self.limits.max_payload_bytes,
                                               max_depth=self.limits.max_json_depth)
        except PayloadError as exc:
            return self._refuse(ident.verb, ident.user, ident.role, str(exc))
        return await self.handle(ident.verb, payload, sender=ident.user, role=ident.role)

    def _refuse(self, verb: str, user: str, role: str, reason: str) -> Reply:
        self.refused += 1
        reply = rejected(reason)
        self._record(verb, {}, reply, sender=user, role=role)
        return reply

    async def handle(self, verb: str, payload: Any, *, sender: str = "local", role: str = "admin") -> Reply:
        """Validate and run one command (``handle_key`` calls this; tests and components may call it directly)."""
        v = self.verbs.get(verb)
        if v is None:
            reply = rejected(f"unknown verb {verb!r} (known: {', '.join(sorted(self.verbs))})")
            self._record(verb, {}, reply, sender=sender, role=role)
            return reply
        try:
            kwargs = parse_args(v.args, payload)
        except ArgError as exc:
            reply = rejected(str(exc))
            self._record(verb, payload if isinstance(payload, dict) else {}, reply, sender=sender, role=role)
            return reply
        self._sender = (sender, role)
        try:
            reply = await v.handler(**kwargs)
        except CommandError as exc:
            reply = rejected(f"vehicle refused: {exc}", result=exc.result_name)
        except CommandTimeout as exc:
            reply = rejected(f"vehicle did not answer: {exc}")
        except (OffboardError, ValueError) as exc:
            reply = rejected(str(exc)[:500])
        except BridgeError as exc:          # params, missions, link: a typed failure, said plainly
            reply = rejected(f"{type(exc).__name__}: {str(exc)[:500]}")
        if not isinstance(reply, Reply):
            reply = rejected(f"internal error: handler for {verb!r} returned {type(reply).__name__}")
        self._record(verb, kwargs, reply, sender=sender, role=role)
        return reply

    @property
    def sender(self) -> tuple[str, str]:
        """(user, role) of the command being handled (handlers that care about who asks read it first)."""
        return getattr(self, "_sender", ("local", "admin"))

    def _record(self, verb: str, args: dict, reply: Reply, *, sender: str = "local", role: str = "") -> None:
        from companion.security import excerpt
        now = self.clock.now_s()
        cap = self.limits.audit_excerpt_chars
        shown = {str(k)[:40]: (v if isinstance(v, (int, float, bool)) or v is None else excerpt(v, cap))
                 for k, v in list(args.items())[:16]}
        self.bus.publish(OperatorCommand(verb, tuple(sorted(shown.items())), now, reply.accepted,
                                         reply.reason[:cap * 2], sender))
        self.bus.publish(Event("operator_command", now, "operator",
                               {"verb": excerpt(verb, 40), "sender": sender, "role": role, "args": shown,
                                "accepted": reply.accepted, "reason": reply.reason[:cap * 2]}))

    async def _help(self) -> Reply:
        from companion.security import VERB_ROLE
        return accepted("verbs", verbs={n: {"doc": v.doc, "role": VERB_ROLE.get(n, "operator"),
                                            "args": [a.describe() for a in v.args]}
                                        for n, v in sorted(self.verbs.items())})

    async def _who(self) -> Reply:
        user, role = self.sender
        return accepted(f"{user} ({role})", user=user, role=role, authenticated=self.access.authenticated)

    async def start(self, tg: asyncio.TaskGroup) -> None:
        self._started = True
        if self.zenoh is not None:
            for key in self.command_keys():
                self.zenoh.raw_queryable(key, lambda k, raw: self._reply_dict(k, raw))

    async def _reply_dict(self, key: str, raw: bytes) -> dict:
        return (await self.handle_key(key, raw)).as_dict()

    async def stop(self) -> None:
        self._started = False


# ---------------------------------------------------------------------------------------------- vehicle verbs


class VehicleVerbs:
    """arm, disarm, takeoff, goto, hold, land, rtl on a ``mavlink_bridge.System``.  A component.

    Motion goes through ``motion`` (``companion.compose.OperatorMotion``: the same path planner, path monitor
    and Primitive Supervisor as a mission, and the arbitration with the executive): goto is planned around
    what the map holds and refused when unreachable.  Without a motion layer (a bare ``CompanionApp``) goto is
    refused and hold / land / return are the autopilot's own modes.
    """

    def __init__(self, operator: Operator, system, settings, *, clock: Clock, bus: Bus | None = None):
        self.op = operator
        self.system = system
        self.s = settings
        self.clock = clock
        self.bus = bus or operator.bus
        self.motion = None          # set by the composition root (companion/compose.py)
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
          doc="fly to a local NED position along a planned path and hold there")
        r("hold", self.hold, (), doc="stop and hold position (AUTO.LOITER)")
        r("land", self.land, (), doc="land where it is")
        r("rtl", self.rtl, (), doc="return to launch and land")

    async def start(self, tg: asyncio.TaskGroup) -> None:
        self._tg = tg

    async def stop(self) -> None:
        if self.motion is not None:
            await self.motion.cancel()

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

    async def _refusal(self, verb: str) -> str | None:
        if (why := self._link_reason()) is not None:
            return why
        if self.motion is not None:
            user, role = self.op.sender
            return await self.motion.authorize(verb, user, role)
        return None

    # ------------------------------------------------------------------ verbs

    async def arm(self) -> Reply:
        if (why := await self._refusal("arm")) is not None:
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
        if (why := await self._refusal("takeoff")) is not None:
            return rejected(why)
        if self._flying():
            return rejected("already flying")
        alt = self.s.takeoff_alt_m if alt_m is None else alt_m
        if alt < self.s.min_goto_altitude_m or alt > self.s.max_goto_altitude_m:
            return rejected(f"take-off height {alt:g} m is outside [{self.s.min_goto_altitude_m:g}, "
                            f"{self.s.max_goto_altitude_m:g}] m")
        if self.system.state.mode == "OFFBOARD":
            # PX4 keeps OFFBOARD after landing in it and refuses to arm until the mode changes
            await self.system.action.hold()
        if self.motion is not None:
            return await self._takeoff_through_motion(alt)
        if not self.system.state.armed:
            await self.system.action.arm()
        await self.system.action.takeoff(alt)
        return accepted(f"taking off to {alt:g} m", alt_m=alt)

    TAKEOFF_ANSWER_WALL_S = 8.0     # an operator's query waits 10 s of wall time (zenoh_iface)

    async def _takeoff_through_motion(self, alt: float) -> Reply:
        """Take off through the motion layer and answer with its outcome - or, when it is still climbing
        after ``TAKEOFF_ANSWER_WALL_S`` of wall time, answer "taking off" and let it go on: a real PX4
        climbs 2.5 m in about 10 s, longer than an operator's query waits, and a query that times out
        cancels its handler (the take-off with it).  A take-off still going when the answer leaves reports
        its end as an ``operator_takeoff`` event."""
        async def run():
            try:
                return await self.motion.takeoff(alt)
            except Exception as exc:      # noqa: BLE001 - reported as the take-off's outcome, never lost
                from companion.executive.runtime import Outcome
                return Outcome(False, f"{type(exc).__name__}: {exc}")

        create = self._tg.create_task if self._tg is not None else asyncio.get_running_loop().create_task
        task = create(run(), name="operator-takeoff")
        self._takeoff_task = task
        await asyncio.wait({task}, timeout=self.TAKEOFF_ANSWER_WALL_S)
        if task.done():
            out = task.result()
            if not out.ok:
                return rejected(f"take-off failed: {out.reason}")
            return accepted(f"took off to {alt:g} m", alt_m=alt)

        def report(t: asyncio.Task) -> None:
            if t.cancelled():
                return
            out = t.result()
            self.bus.publish(Event("operator_takeoff", self.clock.now_s(), "operator",
                                   {"alt_m": alt, "ok": out.ok, "reason": out.reason}))

        task.add_done_callback(report)
        return accepted(f"taking off to {alt:g} m", alt_m=alt, in_progress=True)

    async def goto(self, north_m: float, east_m: float, down_m: float, yaw_rad: float | None) -> Reply:
        if (why := await self._refusal("goto")) is not None:
            return rejected(why)
        t = getattr(self, "_takeoff_task", None)
        if t is not None and not t.done():
            # right after "taking off": let the climb finish first (within this command's answer time)
            await asyncio.wait({t}, timeout=self.TAKEOFF_ANSWER_WALL_S)
            if not t.done():
                return rejected("still taking off: send the goto again in a moment")
        st = self.system.state
        if not self._flying():
            return rejected("not flying: take off first")
        if st.position_ned_m is None:
            return rejected("no position estimate")
        if self.motion is None:
            return rejected("no planner in this companion: goto needs the composed service")
        height = -down_m
        if height < self.s.min_goto_altitude_m:
            return rejected(f"target height {height:g} m is below the minimum {self.s.min_goto_altitude_m:g} m")
        if height > self.s.max_goto_altitude_m:
            return rejected(f"target height {height:g} m is above the maximum {self.s.max_goto_altitude_m:g} m")
        dist = math.dist(st.position_ned_m, (north_m, east_m, down_m))
        if dist > self.s.max_goto_distance_m:
            return rejected(f"target is {dist:.1f} m away, "
                            f"more than max_goto_distance_m {self.s.max_goto_distance_m:g}")
        yaw = (st.yaw_rad or 0.0) if yaw_rad is None else yaw_rad
        out = await self.motion.goto((north_m, east_m, down_m), yaw, tg=self._tg)
        if not out.ok:
            return rejected(f"goto refused: {out.reason}")
        return accepted(f"going to ({north_m:g}, {east_m:g}, {down_m:g}) along a planned path",
                        distance_m=round(dist, 3), **(out.data or {}))

    async def _mode(self, verb: str, what: str) -> Reply:
        if (why := await self._refusal(verb)) is not None:
            return rejected(why)
        if self.motion is not None:
            await getattr(self.motion, verb)()
        else:
            await getattr(self.system.action, {"hold": "hold", "land": "land", "rtl": "rtl"}[verb])()
        return accepted(what)

    async def hold(self) -> Reply:
        return await self._mode("hold", "holding")

    async def land(self) -> Reply:
        return await self._mode("land", "landing")

    async def rtl(self) -> Reply:
        return await self._mode("rtl", "returning to launch")
