"""Who may talk to the companion over zenoh, and what they may do: authentication, roles, input limits.

What it is for: the operator interface listens on a network, so it authenticates and authorizes with zenoh's own
mechanisms (no hand-made crypto):

- **authentication**: zenoh's user/password (``transport/auth/usrpwd``, a dictionary file of ``user:password``
  lines) and TLS / mutual TLS (``transport/link/tls``) when configured.  An unauthenticated peer cannot open a
  session with the companion at all.
- **identity in the key**: with authentication on, user ``alice`` sends her commands to
  ``asv/<id>/cmd/<verb>/@alice`` and zenoh's access control (generated here) lets each user query only the keys
  that end in her own ``@name`` (a verbatim chunk: no wildcard matches it), so the name the companion reads from
  the key is the authenticated user.  Without authentication the keys are ``asv/<id>/cmd/<verb>`` and the sender
  is ``anonymous``; that is allowed only when every zenoh endpoint is loopback (this machine's processes).
- **roles**: viewer (telemetry, status, the executive's state), operator (motion and mission commands), admin
  (parameters and configuration); a ``sensor`` role may publish ``sensors/**`` (a camera driver, ``asv sim``).
  zenoh's ACL keeps every subject to its own keys; the companion refuses a verb above the sender's role with the
  reason, and audits every command with its sender.
- **input limits**: payload size and JSON depth caps, duplicate JSON keys refused, wildcards refused, and error
  messages that echo only a short excerpt of what was sent.

Consumes: ``SecuritySettings`` (the ``security:`` config section) and the files it names; the zenoh endpoints.
Produces: the zenoh config keys (``zenoh_config_entries``), ``Identity`` of a command key, ``parse_payload``.
"""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from asv_common.yamlio import ConfigError, Fields, load_yaml

ROLES = ("viewer", "operator", "admin")
SENSOR_ROLE = "sensor"
#: a companion logging into a router (``asv router``): it may publish and offer only its own ``asv/<name>/**``
VEHICLE_ROLE = "vehicle"
RANK = {"none": -1, "sensor": -1, "vehicle": -1, "viewer": 0, "operator": 1, "admin": 2}

#: the lowest role that may use a verb; verbs not listed need "operator"
VERB_ROLE = {
    "help": "viewer", "executive": "viewer", "status": "viewer", "who": "viewer", "teleop_stats": "viewer",
    "autonomy": "viewer",
    "param_get": "admin", "param_set": "admin", "config": "admin",
}

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]", "::1")


class SecurityError(ConfigError):
    """A security setting or a credentials file is unusable (the message says which and why)."""


def excerpt(value: Any, limit: int = 80) -> str:
    """A short, safe rendering of untrusted input for error messages and logs."""
    try:
        text = value if isinstance(value, str) else repr(value)
    except Exception:      # a repr that raises: say what type it was
        text = f"<{type(value).__name__}>"
    text = text.replace("\n", "\\n")
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} chars)"


# ---------------------------------------------------------------------------------------------- files


def check_private(path: Path, what: str) -> None:
    """Credentials must not be readable by group or others (like ssh's keys)."""
    try:
        st = path.stat()
    except OSError as exc:
        raise SecurityError(f"{what} {path}: {exc.strerror}", source=str(path)) from None
    if not stat.S_ISREG(st.st_mode):
        raise SecurityError(f"{what} {path} is not a regular file", source=str(path))
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SecurityError(f"{what} {path} is readable by others (mode {stat.S_IMODE(st.st_mode):o}): "
                            f"chmod 600 {path}", source=str(path))


def _read_small(path: Path, what: str, limit: int = 1 << 20) -> str:
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise SecurityError(f"{what}: {exc.strerror}", source=str(path)) from None
    if len(data) > limit:
        raise SecurityError(f"{what}: larger than {limit} bytes", source=str(path))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise SecurityError(f"{what}: not UTF-8 text", source=str(path)) from None


def _plain_name(name: str) -> bool:
    return bool(name) and len(name) <= 64 and all(c.isalnum() or c in "_-." for c in name)


def load_users(path: Path) -> dict[str, str]:
    """A zenoh usrpwd dictionary file: ``user:password`` per line (``#`` comments); private (mode 600)."""
    check_private(path, "users file")
    users: dict[str, str] = {}
    for n, line in enumerate(_read_small(path, "users file").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, pw = line.partition(":")
        if not sep or not _plain_name(user) or not pw:
            raise SecurityError("expected user:password (user: letters, digits, _ - .)", source=str(path), line=n)
        if user in users:
            raise SecurityError(f"user {user!r} listed twice", source=str(path), line=n)
        users[user] = pw
    if not users:
        raise SecurityError("no users in the file", source=str(path))
    return users


def load_credentials(path: Path) -> tuple[str, str]:
    """One ``user:password`` line (a client's own credentials); private (mode 600)."""
    check_private(path, "credentials file")
    lines = [ln.strip() for ln in _read_small(path, "credentials file", 4096).splitlines()
             if ln.strip() and not ln.strip().startswith("#")]
    if len(lines) != 1:
        raise SecurityError("expected exactly one user:password line", source=str(path))
    user, sep, pw = lines[0].partition(":")
    if not sep or not _plain_name(user) or not pw:
        raise SecurityError("expected user:password (user: letters, digits, _ - .)", source=str(path))
    return user, pw


def load_roles(path: Path) -> dict[str, str]:
    """``users: {alice: operator, bob: viewer, camera: sensor, asv1: vehicle}`` (TLS: certificate common names as
    the keys; ``vehicle``: a companion's login to a router, named as its vehicle id)."""
    top = Fields(load_yaml(path), str(path))
    users = top.sub("users")
    roles: dict[str, str] = {}
    for name in list(users.data):
        if not isinstance(name, str) or not _plain_name(name):
            raise users.error(str(name)[:40], "a user name is letters, digits, _ - . (at most 64)")
        roles[name] = users.str(name, choices=ROLES + (SENSOR_ROLE, VEHICLE_ROLE))
    users.done()
    top.done()
    if not roles:
        raise top.error("users", "no users")
    return roles


# ---------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True, slots=True)
class Access:
    """What the security settings came to, for the zenoh session and the operator interface."""

    authenticated: bool                 # peers must authenticate (usrpwd or mTLS)
    users: dict                         # user -> password (the companion's dictionary), {} without auth
    roles: dict                         # user (or certificate CN) -> role
    anonymous_role: str                 # role of unauthenticated local peers (only without authentication)
    own_credentials: tuple | None       # (user, password) the companion presents to routers / peers


def endpoint_host(endpoint: str) -> str:
    """``tcp/127.0.0.1:7447`` -> ``127.0.0.1``; ``tls/[::1]:7447`` -> ``[::1]``."""
    rest = endpoint.split("/", 1)[1] if "/" in endpoint else endpoint
    rest = rest.split("#", 1)[0].split("?", 1)[0]
    if rest.startswith("["):
        return rest[: rest.find("]") + 1]
    return rest.rsplit(":", 1)[0]


def is_loopback(endpoint: str) -> bool:
    return endpoint_host(endpoint) in LOOPBACK_HOSTS or endpoint_host(endpoint).startswith("127.")


def resolve_access(settings, *, listen: tuple[str, ...], connect: tuple[str, ...],
                   base_dir: Path | None = None) -> Access:
    """Check the security settings against the endpoints; ``SecurityError`` naming the setting if unsafe."""
    def path(p: str) -> Path:
        q = Path(p).expanduser()
        return q if q.is_absolute() or base_dir is None else base_dir / q

    users: dict[str, str] = {}
    roles: dict[str, str] = {}
    own = None
    tls_mtls = bool(settings.tls_mtls)
    if settings.users_file:
        users = load_users(path(settings.users_file))
    if settings.roles_file:
        roles = load_roles(path(settings.roles_file))
    if settings.credentials_file:
        own = load_credentials(path(settings.credentials_file))
    # behind an authenticating router (asv router): the companion logs in with its own credentials and the router's
    # access control keeps each user to her own ``@name`` keys; the companion then must not listen itself, or a
    # local peer could reach it past the router and claim any name
    routed = own is not None and bool(roles) and not users and not tls_mtls
    authenticated = bool(users) or tls_mtls or routed
    if routed and listen:
        raise SecurityError(f"commands authenticated by a router (credentials_file and roles_file, no users_file) "
                            f"need a companion that does not listen itself: zenoh.listen is {list(listen)}; set "
                            "zenoh.listen: [] and zenoh.mode: client", field="zenoh.listen")
    if authenticated and not roles:
        raise SecurityError("authentication without a roles file: nobody would be allowed anything",
                            field="security.roles_file")
    if users:
        unknown = sorted(set(roles) - set(users) - ({own[0]} if own else set()))
        if unknown and not tls_mtls:
            raise SecurityError(f"roles for users the users file does not list: {', '.join(unknown)}",
                                field="security.roles_file")
    if settings.tls_certificate or settings.tls_private_key or tls_mtls:
        for name in ("tls_certificate", "tls_private_key", "tls_root_ca_certificate"):
            if not getattr(settings, name):
                raise SecurityError("TLS needs a certificate, its private key and the root CA",
                                    field=f"security.{name}")
        check_private(path(settings.tls_private_key), "TLS private key")
    open_to_network = [e for e in tuple(listen) + tuple(connect) if not is_loopback(e)]
    if open_to_network and not authenticated:
        raise SecurityError(f"zenoh endpoint {open_to_network[0]} is not loopback: commands from the network need "
                            "authentication (security.users_file with security.roles_file, or mutual TLS)",
                            field="security.users_file")
    if open_to_network and any(e.startswith("tcp/") for e in listen if not is_loopback(e)) and \
            not settings.allow_plain_tcp:
        raise SecurityError(f"listening on {open_to_network[0]} without TLS sends passwords in the clear: use a "
                            "tls/ endpoint or set security.allow_plain_tcp (a trusted network)",
                            field="security.allow_plain_tcp")
    return Access(authenticated, users, roles, "none" if authenticated else settings.anonymous_role, own)


def zenoh_config_entries(access: Access, settings, vehicle_id: str, *, base_dir: Path | None = None) -> dict:
    """The zenoh config keys (json5 path -> value) that authenticate peers and keep each to its own keys."""
    def path(p: str) -> str:
        q = Path(p).expanduser()
        return str(q if q.is_absolute() or base_dir is None else base_dir / q)

    out: dict[str, Any] = {}
    up: dict[str, str] = {}
    if access.users:
        up["dictionary_file"] = path(settings.users_file)
    if access.own_credentials:
        up["user"], up["password"] = access.own_credentials
    if up:
        out["transport/auth/usrpwd"] = up
    if settings.tls_certificate:
        out["transport/link/tls"] = {
            "listen_certificate": path(settings.tls_certificate),
            "listen_private_key": path(settings.tls_private_key),
            "root_ca_certificate": path(settings.tls_root_ca_certificate),
            "connect_certificate": path(settings.tls_certificate),
            "connect_private_key": path(settings.tls_private_key),
            "enable_mtls": bool(settings.tls_mtls)}
    if access.users or settings.tls_mtls:      # it authenticates its own peers (behind a router: the router does)
        out["access_control"] = access_control(access, vehicle_id, tls=bool(settings.tls_mtls))
    return out


def access_control(access: Access, vehicle_id: str, *, tls: bool = False) -> dict:
    """zenoh ACL: deny by default; each subject to its own command keys, its role's reads, sensors' writes."""
    p = f"asv/{vehicle_id}"
    views = [f"{p}/telemetry/**", f"{p}/events", f"{p}/executive/**", f"{p}/map/summary", f"{p}/fleet/**"]
    rules: list[dict] = [
        # the companion's own declarations reach everyone it talks to (a declaration alone grants nothing)
        {"id": "declarations", "permission": "allow", "flows": ["egress"],
         "messages": ["declare_subscriber", "declare_queryable", "liveliness_token"], "key_exprs": [f"{p}/**"]},
        {"id": "view", "permission": "allow", "flows": ["ingress", "egress"],
         "messages": ["put", "declare_subscriber"], "key_exprs": views},
        {"id": "view_queries", "permission": "allow", "flows": ["ingress", "egress"],
         "messages": ["query", "reply"], "key_exprs": [f"{p}/status", f"{p}/map/snapshot", f"{p}/map/planes"]},
        {"id": "presence", "permission": "allow", "flows": ["ingress", "egress"],
         "messages": ["liveliness_query", "declare_liveliness_subscriber"], "key_exprs": [f"{p}/alive"]},
        {"id": "sensors", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": [f"{p}/sensors/**"]},
        {"id": "sensor_subscriptions", "permission": "allow", "flows": ["egress"],
         "messages": ["declare_subscriber"], "key_exprs": [f"{p}/sensors/**"]},
    ]
    subjects: list[dict] = []
    policies: list[dict] = []
    for user, role in sorted(access.roles.items()):
        sid = f"user_{user}"
        subj: dict[str, Any] = {"id": sid}
        subj["cert_common_names" if tls and user not in access.users else "usernames"] = [user]
        subjects.append(subj)
        if role == SENSOR_ROLE:
            policies.append({"rules": ["declarations", "sensors", "sensor_subscriptions"], "subjects": [sid]})
            continue
        if role == VEHICLE_ROLE:          # another vehicle of the fleet: it watches, it never commands
            policies.append({"rules": ["declarations", "view", "view_queries", "presence"], "subjects": [sid]})
            continue
        # ``**`` never covers a verbatim ``@user`` chunk: each user's own keys are declared and allowed here
        own = f"cmd_{user}"
        rules.append({"id": own, "permission": "allow", "flows": ["ingress", "egress"],
                      "messages": ["query", "reply", "declare_queryable"], "key_exprs": [f"{p}/cmd/*/@{user}"]})
        mine = ["declarations", "view", "view_queries", "presence", own]
        if RANK[role] >= RANK["operator"]:
            tele = f"teleop_{user}"
            rules.append({"id": tele, "permission": "allow", "flows": ["ingress", "egress"],
                          "messages": ["put", "declare_subscriber"], "key_exprs": [f"{p}/teleop/@{user}"]})
            mine.append(tele)
        policies.append({"rules": mine, "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


#: what every vehicle of a fleet reads of the others (companion/fleet.py): committed trajectories and fleet news
FLEET_SHARED = ("executive/trajectory", "fleet/**")
#: what a viewer reads of every vehicle
FLEET_VIEWS = ("telemetry/**", "events", "executive/**", "map/summary", "fleet/**", "alive")
FLEET_QUERIES = ("status", "map/snapshot", "map/planes")


def fleet_access_control(access: Access, *, tls: bool = False) -> dict:
    """The router's zenoh ACL for a fleet (``asv router``): deny by default; a ``vehicle`` (a companion's login,
    named as its vehicle id) publishes, offers and declares only under its own ``asv/<name>/**`` and reads the
    others' shared keys (``FLEET_SHARED``); viewers read every vehicle's views and status; operators and admins
    also command, each only through the keys that end in her own ``@name`` (``**`` never matches such a verbatim
    chunk, so nobody can send as somebody else); the companion still checks the verb against the role."""
    users = sorted(u for u, r in access.roles.items() if r not in (VEHICLE_ROLE, SENSOR_ROLE))
    commanders = [u for u in users if RANK[access.roles[u]] >= RANK["viewer"]]
    both = ["ingress", "egress"]
    rules: list[dict] = [
        # the router tells everyone what is declared (a declaration alone grants nothing)
        {"id": "declarations_out", "permission": "allow", "flows": ["egress"],
         "messages": ["declare_subscriber", "declare_queryable", "liveliness_token",
                      "declare_liveliness_subscriber"], "key_exprs": ["asv/**"]},
        {"id": "views", "permission": "allow", "flows": both,
         "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": [f"asv/*/{k}" for k in FLEET_VIEWS]},
        {"id": "views_in", "permission": "allow", "flows": ["egress"], "messages": ["put", "liveliness_token"],
         "key_exprs": [f"asv/*/{k}" for k in FLEET_VIEWS]},
        {"id": "view_queries", "permission": "allow", "flows": ["ingress"], "messages": ["query"],
         "key_exprs": [f"asv/*/{k}" for k in FLEET_QUERIES]},
        {"id": "view_replies", "permission": "allow", "flows": ["egress"], "messages": ["reply"],
         "key_exprs": [f"asv/*/{k}" for k in FLEET_QUERIES]},
    ]
    subjects: list[dict] = []
    policies: list[dict] = []
    for user in users:
        rules.append({"id": f"cmd_{user}", "permission": "allow", "flows": both, "messages": ["query", "reply"],
                      "key_exprs": [f"asv/*/cmd/*/@{user}"]})
        if RANK[access.roles[user]] >= RANK["operator"]:
            rules.append({"id": f"teleop_{user}", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                          "key_exprs": [f"asv/*/teleop/@{user}"]})
    for name, role in sorted(access.roles.items()):
        sid = f"user_{name}"
        subj: dict[str, Any] = {"id": sid}
        subj["cert_common_names" if tls and name not in access.users else "usernames"] = [name]
        subjects.append(subj)
        if role == VEHICLE_ROLE:
            own = f"asv/{name}"
            rules.append({"id": f"vehicle_{name}", "permission": "allow", "flows": ["ingress"],
                          "messages": ["put", "delete", "declare_subscriber", "declare_queryable", "reply",
                                       "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
                                       "query"], "key_exprs": [f"{own}/**"]})
            rules.append({"id": f"vehicle_{name}_out", "permission": "allow", "flows": ["egress"],
                          "messages": ["put", "query", "reply"], "key_exprs": [f"{own}/**"]
                          + [f"{own}/cmd/*/@{u}" for u in commanders] + [f"{own}/teleop/@{u}" for u in commanders]})
            # it reads the others' shared keys (puts reach it) but publishes only its own (the rule above)
            rules.append({"id": f"vehicle_{name}_fleet", "permission": "allow", "flows": both,
                          "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
                          "key_exprs": [f"asv/*/{k}" for k in FLEET_SHARED] + ["asv/*/alive"]})
            rules.append({"id": f"vehicle_{name}_fleet_in", "permission": "allow", "flows": ["egress"],
                          "messages": ["put", "liveliness_token"],
                          "key_exprs": [f"asv/*/{k}" for k in FLEET_SHARED] + ["asv/*/alive"]})
            rules.append({"id": f"vehicle_{name}_own_cmds", "permission": "allow", "flows": ["ingress"],
                          "messages": ["declare_queryable", "reply"],
                          "key_exprs": [f"{own}/cmd/*/@{u}" for u in commanders] or [f"{own}/cmd/*"]})
            policies.append({"rules": ["declarations_out", f"vehicle_{name}", f"vehicle_{name}_out",
                                       f"vehicle_{name}_fleet", f"vehicle_{name}_fleet_in",
                                       f"vehicle_{name}_own_cmds"], "subjects": [sid]})
        elif role == SENSOR_ROLE:
            rules.append({"id": f"sensor_{name}", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                          "key_exprs": ["asv/*/sensors/**"]})
            policies.append({"rules": ["declarations_out", f"sensor_{name}"], "subjects": [sid]})
        else:
            mine = ["declarations_out", "views", "views_in", "view_queries", "view_replies", f"cmd_{name}"]
            if RANK[role] >= RANK["operator"]:
                mine.append(f"teleop_{name}")
            policies.append({"rules": mine, "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


# ---------------------------------------------------------------------------------------------- commands


@dataclass(frozen=True, slots=True)
class Identity:
    verb: str
    user: str            # the authenticated user, or "anonymous"
    role: str


class CommandKeyError(ValueError):
    pass


def identify(key: str, prefix: str, access: Access) -> Identity:
    """The verb and sender of a command key (``<prefix>/cmd/<verb>[/@<user>]``); wildcards are refused."""
    if any(c in key for c in "*$?#"):
        raise CommandKeyError(f"wildcard key expressions are refused: {excerpt(key, 120)}")
    head = f"{prefix}/cmd/"
    if not key.startswith(head):
        raise CommandKeyError(f"not a command key: {excerpt(key, 120)}")
    parts = key[len(head):].split("/")
    if len(parts) == 1:
        if access.authenticated:
            raise CommandKeyError("commands need an identity (asv op --credentials FILE)")
        return Identity(parts[0], "anonymous", access.anonymous_role)
    if len(parts) == 2 and parts[1].startswith("@") and access.authenticated:
        user = parts[1][1:]
        return Identity(parts[0], user, access.roles.get(user, "none"))
    raise CommandKeyError(f"malformed command key: {excerpt(key, 120)}")


def allowed(role: str, verb: str) -> bool:
    need = VERB_ROLE.get(verb, "operator")
    return RANK.get(role, -1) >= RANK[need]


class PayloadError(ValueError):
    pass


def parse_payload(raw: bytes, *, max_bytes: int, max_depth: int) -> Any:
    """JSON from an untrusted sender: size and depth capped, duplicate keys refused, short error messages."""
    if len(raw) > max_bytes:
        raise PayloadError(f"payload of {len(raw)} bytes is larger than the limit of {max_bytes}")
    if not raw:
        return {}
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise PayloadError("payload is not UTF-8 text") from None
    # depth first, on the raw text (the JSON parser would recurse before any check could run)
    depth = level = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            level += 1
            depth = max(depth, level)
            if depth > max_depth:
                raise PayloadError(f"payload nests deeper than {max_depth} levels")
        elif ch in "]}":
            level -= 1

    def pairs(items):
        out = {}
        for k, v in items:
            if k in out:
                raise PayloadError(f"duplicate key {excerpt(k, 40)} in the payload")
            out[k] = v
        return out
    try:
        return json.loads(text, object_pairs_hook=pairs)
    except PayloadError:
        raise
    except (ValueError, RecursionError) as exc:
        raise PayloadError(f"payload is not valid JSON ({excerpt(str(exc), 60)}): {excerpt(text, 60)}") from None


def file_mode_ok(path: str) -> bool:
    """For tests and ``asv keys``: whether a file is private (mode 600 or stricter)."""
    try:
        return not (os.stat(path).st_mode & (stat.S_IRWXG | stat.S_IRWXO))
    except OSError:
        return False


__all__ = ["Access", "CommandKeyError", "Identity", "PayloadError", "ROLES", "SecurityError", "VERB_ROLE",
           "access_control", "allowed", "fleet_access_control",
           "VEHICLE_ROLE", "check_private", "excerpt", "identify", "is_loopback", "load_credentials",
           "load_roles", "load_users", "parse_payload", "resolve_access", "zenoh_config_entries"]
