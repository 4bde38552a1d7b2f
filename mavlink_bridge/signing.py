"""MAVLink 2 message signing: a secret key, outgoing packets signed, incoming unsigned refused except
an explicit whitelist, and the signing timestamp persisted so it stays monotonic across restarts.

Consumes: a 32-byte key (from hex, a key file or a passphrase hashed with SHA-256 as MAVProxy does)
and an optional timestamp file.  Produces: ``Signing`` that configures a pymavlink ``MAVLink`` object
(``mav.signing``) and counts what it refused.  Spec: MAVLink 2 message signing
(https://mavlink.io/en/guide/message_signing.html): the timestamp is in 10 µs units since
2015-01-01 00:00 UTC, a receiver refuses a (link, system, component) stream whose timestamp does not
increase (replay) and a new stream more than a minute behind its own clock.
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from mavlink_bridge.errors import SigningError
from asv_common.mavlink import mavlink

_EPOCH_2015_S = 1420070400

# Messages a radio or a legacy peripheral sends unsigned; the whitelist is explicit and short.
DEFAULT_UNSIGNED_WHITELIST = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


def signing_timestamp_now(wall_s: float | None = None) -> int:
    """MAVLink signing timestamp (10 µs units since 2015-01-01) for a unix time."""
    t = time.time() if wall_s is None else wall_s
    return int((t - _EPOCH_2015_S) * 100_000)


def key_from_hex(text: str) -> bytes:
    text = text.strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise SigningError("signing key must be 64 hex digits") from None
    if len(key) != 32:
        raise SigningError(f"signing key must be 32 bytes (64 hex digits), got {len(key)} bytes")
    return key


def key_from_passphrase(passphrase: str) -> bytes:
    if not passphrase:
        raise SigningError("empty signing passphrase")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key_file(path: str | Path) -> bytes:
    """A key file holds 64 hex digits (or exactly 32 raw bytes)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningError(f"{p}: cannot read signing key: {exc.strerror}") from None
    if len(raw) == 32:
        return raw
    try:
        return key_from_hex(raw.decode("ascii"))
    except (UnicodeDecodeError, SigningError) as exc:
        raise SigningError(f"{p}: {exc}") from None


@dataclass
class Signing:
    """Signing for one MAVLink connection.  ``apply(mav)`` once, ``save()`` now and then and at close."""

    key: bytes
    link_id: int = 0
    timestamp_path: Path | None = None
    unsigned_whitelist: frozenset[int] = DEFAULT_UNSIGNED_WHITELIST
    refused: int = 0
    refused_ids: dict[int, int] = field(default_factory=dict)
    _mav: object = None

    def __post_init__(self) -> None:
        if not isinstance(self.key, (bytes, bytearray)) or len(self.key) != 32:
            raise SigningError("signing key must be 32 bytes")
        if not 0 <= int(self.link_id) <= 255:
            raise SigningError(f"signing link_id must be 0..255, got {self.link_id}")
        if self.timestamp_path is not None:
            self.timestamp_path = Path(self.timestamp_path)

    def load_timestamp(self) -> int:
        """The persisted timestamp, 0 when there is none (a corrupt file is an error: it names the file)."""
        if self.timestamp_path is None or not self.timestamp_path.exists():
            return 0
        text = self.timestamp_path.read_text(encoding="ascii", errors="replace").strip()
        try:
            return int(text)
        except ValueError:
            raise SigningError(f"{self.timestamp_path}: not a signing timestamp: {text[:40]!r}") from None

    def initial_timestamp(self) -> int:
        """Never below the persisted one: timestamps are monotonic across restarts even if the clock is not."""
        return max(signing_timestamp_now(), self.load_timestamp() + 1)

    def apply(self, mav) -> None:
        mav.signing.secret_key = bytes(self.key)
        mav.signing.link_id = int(self.link_id)
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = self.initial_timestamp()
        mav.signing.allow_unsigned_callback = self._allow_unsigned
        # pymavlink 2.4.50 records a stream's timestamp before it checks the signature, so one forged
        # packet with a far-future timestamp would lock the real sender out; check the hash first.
        mav.check_signature = lambda msgbuf, src_sys, src_comp: self._check_signature(mav, msgbuf, src_sys, src_comp)
        self._mav = mav

    def _check_signature(self, mav, msgbuf: bytearray, src_sys: int, src_comp: int) -> bool:
        sig = mav.signing
        h = hashlib.sha256()
        h.update(sig.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False
        link_id = msgbuf[-13]
        tlow, thigh = mav.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        key = (link_id, src_sys, src_comp)
        last = sig.stream_timestamps.get(key)
        if last is not None:
            if timestamp <= last:            # replay, or a reordered old packet
                return False
        elif timestamp + 6000 * 1000 < sig.timestamp:   # a new stream more than a minute behind us
            return False
        sig.stream_timestamps[key] = timestamp
        sig.timestamp = max(sig.timestamp, timestamp)
        return True

    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        # pymavlink asks this both for unsigned packets and for packets whose signature or timestamp
        # failed: only the whitelist passes.
        if msg_id in self.unsigned_whitelist:
            return True
        self.refused += 1
        self.refused_ids[msg_id] = self.refused_ids.get(msg_id, 0) + 1
        return False

    @property
    def timestamp(self) -> int:
        return 0 if self._mav is None else int(self._mav.signing.timestamp)

    def save(self) -> None:
        if self.timestamp_path is None or self._mav is None:
            return
        # keep our clock ahead of what we have used so far, then write atomically
        ts = max(self.timestamp, signing_timestamp_now())
        tmp = self.timestamp_path.with_suffix(self.timestamp_path.suffix + ".tmp")
        self.timestamp_path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(f"{ts}\n", encoding="ascii")
        os.replace(tmp, self.timestamp_path)
