"""The operator's side of the zenoh interface: ``asv op`` and anything else that commands a companion.

``OpClient.open(endpoints, vehicle_id, credentials=(user, password) | None)`` opens a zenoh session (with
zenoh's user/password authentication when credentials are given) and sends commands to
``asv/<id>/cmd/<verb>`` — or, authenticated, to ``asv/<id>/cmd/<verb>/@<user>``, the key zenoh's access control
reserves for that user (companion/security.py).  ``call(verb, payload)`` returns the reply dict
(``{"accepted": bool, "reason": str, ...}``); no reply within the timeout is a rejection that says why.
"""

from __future__ import annotations

import json
import time
from typing import Any

from companion.security import excerpt
from companion.zenoh_iface import query_json, zenoh_config


class OpClient:
    def __init__(self, session, vehicle_id: str, user: str | None = None, *, timeout_s: float = 15.0):
        self.session = session
        self.vehicle_id = vehicle_id
        self.prefix = f"asv/{vehicle_id}"
        self.user = user
        self.timeout_s = timeout_s

    @classmethod
    def open(cls, endpoints: tuple[str, ...], vehicle_id: str, credentials: tuple[str, str] | None = None, *,
             timeout_s: float = 15.0, settle_s: float = 0.3) -> "OpClient":
        import zenoh
        c = zenoh_config("peer", connect=endpoints)
        if credentials is not None:
            c.insert_json5("transport/auth/usrpwd", json.dumps({"user": credentials[0], "password": credentials[1]}))
        session = zenoh.open(c)
        if settle_s > 0:
            time.sleep(settle_s)          # let the session reach its peer before the first query
        return cls(session, vehicle_id, credentials[0] if credentials else None, timeout_s=timeout_s)

    def command_key(self, verb: str) -> str:
        return f"{self.prefix}/cmd/{verb}" + (f"/@{self.user}" if self.user else "")

    def call(self, verb: str, payload: Any = None, *, timeout_s: float | None = None) -> dict:
        rep = query_json(self.session, self.command_key(verb), payload if payload is not None else {},
                         timeout_s=self.timeout_s if timeout_s is None else timeout_s)
        if not rep.get("accepted") and str(rep.get("reason", "")).startswith("no reply"):
            rep = dict(rep)
            rep["reason"] += (" — not authorized, or no companion with this vehicle id reachable"
                              if self.user else " — is the companion running (and does it need --credentials)?")
        return rep

    def status(self, *, timeout_s: float | None = None) -> dict:
        rep = query_json(self.session, f"{self.prefix}/status", timeout_s=self.timeout_s if timeout_s is None
                         else timeout_s)
        ex = self.call("executive", {}, timeout_s=3.0)
        if isinstance(ex, dict) and ex.get("accepted"):
            rep = dict(rep)
            rep["executive"] = {k: v for k, v in ex.items() if k not in ("accepted", "reason")}
        return rep

    def close(self) -> None:
        try:
            self.session.close()
        except Exception as exc:      # closing at exit; say it and go on
            print(f"asv op: zenoh close: {excerpt(str(exc))}")


__all__ = ["OpClient"]
