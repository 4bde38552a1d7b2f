"""The companion's zenoh interface: JSON publications and command queryables under ``asv/<vehicle_id>/``.

Consumes: a zenoh session (``open_session(ZenohSettings, ...)``: peer mode by default, multicast
scouting off, explicit tcp endpoints, as FACTS.md found works on one machine without a router) and the
asyncio loop.  Produces: ``publish(topic_key, obj)`` -> ``asv/<id>/<topic_key>`` as JSON,
``queryable("cmd/<verb>", handler)`` where ``handler`` is ``async (payload: dict | None, raw: bytes) ->
dict`` and the reply is JSON ``{"accepted": bool, "reason": str, ...}``; a handler that raises or
times out is answered ``accepted: false`` with the reason.  Zenoh calls back on its own threads; the
handlers run in the companion's event loop (``run_coroutine_threadsafe``) and the reply is sent when
the handler finishes, so a slow command never blocks zenoh's threads.
Keys as in ../shared/DESIGN.md: telemetry/<topic>, events, executive/<topic>, cmd/<verb>, sensors/<sensor>.
"""

from __future__ import annotations

import asyncio
import json
import math
from typing import Any, Awaitable, Callable

import zenoh

QueryHandler = Callable[[Any, bytes], Awaitable[dict]]


def zenoh_config(mode: str = "peer", listen: tuple[str, ...] = (), connect: tuple[str, ...] = (),
                 multicast_scouting: bool = False) -> "zenoh.Config":
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "true" if multicast_scouting else "false")
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return c


def open_session(settings, *, listen: tuple[str, ...] | None = None,
                 connect: tuple[str, ...] | None = None, extra: dict | None = None) -> "zenoh.Session":
    """A session from ``ZenohSettings`` (command-line endpoints, when given, replace the config's); ``extra``:
    more config keys (json5 path -> value), e.g. authentication and access control (companion/security.py)."""
    c = zenoh_config(settings.mode, settings.listen if listen is None else listen,
                     settings.connect if connect is None else connect, settings.multicast_scouting)
    for key, value in (extra or {}).items():
        c.insert_json5(key, json.dumps(value))
    return zenoh.open(c)


def _json_default(o: Any):
    if hasattr(o, "as_dict"):
        return o.as_dict()
    if hasattr(o, "__dataclass_fields__"):
        import dataclasses
        return dataclasses.asdict(o)
    if hasattr(o, "value") and hasattr(o, "name"):     # enums
        return o.name
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _clean(o: Any) -> Any:
    """NaN/inf are not JSON: publish them as null."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def to_json(obj: Any) -> bytes:
    if hasattr(obj, "as_dict"):
        obj = obj.as_dict()
    return json.dumps(_clean(json.loads(json.dumps(obj, default=_json_default))), allow_nan=False).encode()


class Zenoh:
    """``Zenoh(session, vehicle_id)``; call from the event loop (``loop`` defaults to the running one)."""

    def __init__(self, session: "zenoh.Session", vehicle_id: str, *, loop: asyncio.AbstractEventLoop | None = None,
                 query_timeout_s: float = 10.0):
        if not vehicle_id or any(c in vehicle_id for c in "/*$?#"):
            raise ValueError(f"vehicle_id must be a plain non-empty name, got {vehicle_id!r}")
        self.session = session
        self.vehicle_id = vehicle_id
        self.prefix = f"asv/{vehicle_id}"
        self.loop = loop or asyncio.get_running_loop()
        self.query_timeout_s = query_timeout_s
        self._pubs: dict[str, Any] = {}
        self._queryables: dict[str, Any] = {}
        self._subs: list[Any] = []
        self.published = 0
        self.queries = 0

    def key(self, topic_key: str) -> str:
        return f"{self.prefix}/{topic_key.strip('/')}"

    def publish(self, topic_key: str, obj: Any, *, reliable: bool = False) -> None:
        """JSON-encode ``obj`` and put it on ``asv/<id>/<topic_key>``.  Telemetry is best effort
        (latest value matters, drop under congestion); events and replies use ``reliable=True``."""
        pub = self._pubs.get(topic_key)
        if pub is None:
            if reliable:
                pub = self.session.declare_publisher(self.key(topic_key), reliability=zenoh.Reliability.RELIABLE,
                                                     congestion_control=zenoh.CongestionControl.BLOCK)
            else:
                pub = self.session.declare_publisher(self.key(topic_key),
                                                     congestion_control=zenoh.CongestionControl.DROP)
            self._pubs[topic_key] = pub
        pub.put(to_json(obj))
        self.published += 1

    def subscribe(self, topic_key: str, callback: Callable[[str, bytes], None]) -> None:
        """``callback(key, payload)`` in the event loop for every sample under ``asv/<id>/<topic_key>``."""
        loop = self.loop

        def on_sample(sample) -> None:
            data = sample.payload.to_bytes()
            key = str(sample.key_expr)
            loop.call_soon_threadsafe(callback, key, data)

        self._subs.append(self.session.declare_subscriber(self.key(topic_key), on_sample))

    def queryable(self, topic_key: str, handler: QueryHandler) -> None:
        """Offer ``asv/<id>/<topic_key>``; ``handler(payload_json_or_None, raw_bytes) -> reply dict``.
        A payload that is not JSON reaches the handler as ``None`` with the raw bytes."""
        if topic_key in self._queryables:
            self._queryables.pop(topic_key).undeclare()
        loop = self.loop
        timeout = self.query_timeout_s

        def on_query(query) -> None:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            try:
                payload = json.loads(raw) if raw else {}
            except (ValueError, UnicodeDecodeError):
                payload = None

            async def run() -> dict:
                try:
                    return await asyncio.wait_for(handler(payload, raw), timeout)
                except asyncio.TimeoutError:
                    return {"accepted": False, "reason": f"no decision within {timeout:g} s"}
                except Exception as exc:  # a handler bug is a rejection with its reason, never a crash
                    return {"accepted": False, "reason": f"internal error: {type(exc).__name__}: {exc}"}

            fut = asyncio.run_coroutine_threadsafe(run(), loop)

            def done(f) -> None:
                # the reply is sent when the decision is made; zenoh's thread was never blocked
                try:
                    reply = f.result()
                except BaseException as exc:  # cancelled at shutdown
                    reply = {"accepted": False, "reason": f"companion stopping ({type(exc).__name__})"}
                try:
                    query.reply(query.key_expr, to_json(reply))
                    query.drop()
                except Exception:
                    pass
                self.queries += 1

            fut.add_done_callback(done)

        self._queryables[topic_key] = self.session.declare_queryable(self.key(topic_key), on_query)

    def raw_queryable(self, key_expr: str, handler: Callable[[str, bytes], Awaitable[dict]]) -> None:
        """Offer the full key expression ``key_expr``; ``handler(query_key, raw_payload) -> reply dict`` runs in
        the event loop (zenoh's thread is never blocked); the reply is JSON.  The query's own key (which names
        the verb and the sender) reaches the handler unparsed."""
        loop = self.loop
        timeout = self.query_timeout_s

        def on_query(query) -> None:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            key = str(query.key_expr)

            async def run() -> dict:
                try:
                    return await asyncio.wait_for(handler(key, raw), timeout)
                except asyncio.TimeoutError:
                    return {"accepted": False, "reason": f"no decision within {timeout:g} s"}
                except Exception as exc:  # a handler bug is a rejection with its reason, never a crash
                    return {"accepted": False, "reason": f"internal error: {type(exc).__name__}: {str(exc)[:200]}"}

            try:
                fut = asyncio.run_coroutine_threadsafe(run(), loop)
            except RuntimeError:          # the loop is closing: the query times out on its side
                return

            def done(f) -> None:
                try:
                    reply = f.result()
                except BaseException as exc:  # cancelled at shutdown
                    reply = {"accepted": False, "reason": f"companion stopping ({type(exc).__name__})"}
                try:
                    query.reply(query.key_expr, to_json(reply))
                    query.drop()
                except Exception:         # the querier went away: nothing to answer
                    pass
                self.queries += 1

            fut.add_done_callback(done)

        if key_expr in self._queryables:
            self._queryables.pop(key_expr).undeclare()
        self._queryables[key_expr] = self.session.declare_queryable(key_expr, on_query)

    def close(self) -> None:
        for q in self._queryables.values():
            try:
                q.undeclare()
            except Exception:
                pass
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._queryables.clear()
        self._subs.clear()
        self._pubs.clear()


def query_json(session: "zenoh.Session", key: str, payload: Any = None, *, timeout_s: float = 15.0) -> dict:
    """Blocking client side: send a query with a JSON payload, return the first JSON reply.
    ``{"accepted": false, "reason": "no reply ..."}`` when nobody answers."""
    data = to_json(payload) if payload is not None else b""
    for r in session.get(key, payload=data, timeout=timeout_s):
        if r.ok is not None:
            try:
                return json.loads(r.ok.payload.to_bytes())
            except ValueError:
                return {"accepted": False, "reason": "reply is not JSON"}
        return {"accepted": False, "reason": f"error reply: {r.err.payload.to_bytes()!r}"}
    return {"accepted": False, "reason": f"no reply from {key} within {timeout_s:g} s (is the companion running?)"}
