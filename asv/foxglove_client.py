"""A minimal Foxglove WebSocket protocol client: what a Foxglove app does when it connects, in a few lines.

For the tests and ``asv bench viz``: connect (subprotocol ``foxglove.sdk.v1``, or the older
``foxglove.websocket.v1``), read the server's ``serverInfo`` and ``advertise`` messages (channels with their
schemas), ``subscribe(topics)``, then ``messages()`` yields ``(topic, log_time_ns, payload bytes)`` from the
binary ``messageData`` frames (opcode 1: uint32 subscription id, uint64 log time, payload; little-endian), and
``decode(topic, payload)`` turns a payload into a message with the channel's own schema: protobuf through the
FileDescriptorSet the server advertised (``protobuf`` package), JSON as JSON.
Spec: https://github.com/foxglove/ws-protocol (docs/spec.md).  Uses ``websockets`` (BSD-3).
"""

from __future__ import annotations

import base64
import json
import struct
import time
from typing import Iterator

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class FoxgloveClient:
    def __init__(self, url: str, *, open_timeout_s: float = 10.0):
        from websockets.sync.client import connect
        self._conn = connect(url, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=open_timeout_s)
        self.ws = self._conn.__enter__()
        self.server_info: dict = {}
        self.channels: dict[int, dict] = {}          # channel id -> advertisement
        self._subs: dict[int, int] = {}              # subscription id -> channel id
        self._pending: list = []
        self._classes: dict[int, object] = {}
        self.bytes_received = 0

    def close(self) -> None:
        self._conn.__exit__(None, None, None)

    def __enter__(self) -> "FoxgloveClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _handle_text(self, text: str) -> None:
        msg = json.loads(text)
        op = msg.get("op")
        if op == "serverInfo":
            self.server_info = msg
        elif op == "advertise":
            for ch in msg.get("channels", []):
                self.channels[int(ch["id"])] = ch
        elif op == "unadvertise":
            for cid in msg.get("channelIds", []):
                self.channels.pop(int(cid), None)

    def _recv(self, timeout_s: float):
        m = self.ws.recv(timeout=timeout_s)
        self.bytes_received += len(m)
        if isinstance(m, str):
            self._handle_text(m)
            return None
        return m

    def wait_for_topics(self, topics, timeout_s: float = 10.0) -> dict[str, dict]:
        """Read until every topic is advertised; topic -> advertisement (``TimeoutError`` naming the missing)."""
        want = set(topics)
        t_end = time.monotonic() + timeout_s
        while True:
            have = {c["topic"]: c for c in self.channels.values()}
            if want <= set(have):
                return {t: have[t] for t in want}
            left = t_end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"not advertised within {timeout_s:g} s: {sorted(want - set(have))}")
            try:
                m = self._recv(min(left, 0.5))
            except TimeoutError:
                continue
            if m is not None:
                self._pending.append(m)

    def subscribe(self, topics) -> None:
        ads = self.wait_for_topics(topics)
        subs = []
        for ch in ads.values():
            sid = len(self._subs) + 1
            self._subs[sid] = int(ch["id"])
            subs.append({"id": sid, "channelId": int(ch["id"])})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self, duration_s: float) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log_time_ns, payload) of the subscribed channels' messages for ``duration_s``."""
        t_end = time.monotonic() + duration_s
        while True:
            if self._pending:
                m = self._pending.pop(0)
            else:
                left = t_end - time.monotonic()
                if left <= 0:
                    return
                try:
                    m = self._recv(min(left, 0.5))
                except TimeoutError:
                    continue
                if m is None:
                    continue
            if len(m) >= 13 and m[0] == 0x01:
                sid, t_ns = struct.unpack_from("<IQ", m, 1)
                cid = self._subs.get(sid)
                if cid is not None and cid in self.channels:
                    yield self.channels[cid]["topic"], t_ns, bytes(m[13:])
            if time.monotonic() >= t_end:
                return

    def decode(self, topic: str, payload: bytes):
        """The payload as a message of the channel's schema (a protobuf message, or the JSON value)."""
        ch = next(c for c in self.channels.values() if c["topic"] == topic)
        if ch["encoding"] == "json":
            return json.loads(payload)
        if ch["encoding"] != "protobuf":
            raise ValueError(f"{topic}: encoding {ch['encoding']!r} is not decoded here")
        cid = int(ch["id"])
        cls = self._classes.get(cid)
        if cls is None:
            from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
            fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
            pool = descriptor_pool.DescriptorPool()
            for f in fds.file:
                pool.Add(f)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))
            self._classes[cid] = cls
        return cls.FromString(payload)


__all__ = ["FoxgloveClient", "SUBPROTOCOLS"]
