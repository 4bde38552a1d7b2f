"""The force/torque sensor's wire format: batches of wrench samples on ``asv/<vehicle_id>/sensors/wrench``.

For: the sensor's publisher (``asv sim``'s ``sim_autopilot.wrench_pub``, or a sensor driver on a real
companion computer) and its subscriber (``companion.force.ForceSensorComponent``).  Defined once here,
in the shared leaf, as both sides may import it (docs/contracts.md, "Force/torque sensor").

Layout (little-endian), one message = one batch of consecutive samples:

    header  : 4s magic b"ASVW", u16 version (1), u16 count n, u32 sequence (batch counter)
    n times : u64 timestamp_us (the vehicle's clock: time since boot, the clock of MAVLink's
              time_boot_ms and TIMESYNC), 3 x f32 force_frd_n, 3 x f32 torque_frd_n_m

Frame: the sensor frame, body FRD axes at the probe base.  The force is the force the world exerts on
the probe (pushing the probe forward into a wall reads force_frd_n[0] < 0); the torque is about the
sensor origin.  Readings carry the sensor's bias and noise (a user tares it in free flight).
``WireError`` (a ``ValueError``) on anything malformed.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

MAGIC = b"ASVW"
VERSION = 1
_HEADER = struct.Struct("<4sHHI")
_SAMPLE = struct.Struct("<Q6f")
MAX_SAMPLES = 4096


class WireError(ValueError):
    """A wrench message that does not follow the layout."""


@dataclass(frozen=True, slots=True)
class WrenchSample:
    timestamp_us: int                              # vehicle clock
    force_frd_n: tuple[float, float, float]        # on the probe, sensor frame (body FRD axes)
    torque_frd_n_m: tuple[float, float, float]     # about the sensor origin


def encode_batch(samples, sequence: int = 0) -> bytes:
    samples = list(samples)
    if len(samples) > MAX_SAMPLES:
        raise WireError(f"at most {MAX_SAMPLES} samples per message, got {len(samples)}")
    parts = [_HEADER.pack(MAGIC, VERSION, len(samples), int(sequence) & 0xFFFFFFFF)]
    for s in samples:
        vals = (*s.force_frd_n, *s.torque_frd_n_m)
        if len(vals) != 6 or not all(math.isfinite(v) for v in vals) or s.timestamp_us < 0:
            raise WireError(f"bad wrench sample {s!r}")
        parts.append(_SAMPLE.pack(int(s.timestamp_us), *vals))
    return b"".join(parts)


def decode_batch(data: bytes) -> tuple[int, list[WrenchSample]]:
    """(sequence, samples) of one message."""
    if len(data) < _HEADER.size:
        raise WireError(f"wrench message too short ({len(data)} bytes)")
    magic, version, n, seq = _HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise WireError(f"not a wrench message (magic {magic!r})")
    if version != VERSION:
        raise WireError(f"wrench message version {version}, this build reads {VERSION}")
    if len(data) != _HEADER.size + n * _SAMPLE.size:
        raise WireError(f"wrench message of {len(data)} bytes does not hold {n} samples")
    out = []
    for i in range(n):
        t, fx, fy, fz, tx, ty, tz = _SAMPLE.unpack_from(data, _HEADER.size + i * _SAMPLE.size)
        if not all(math.isfinite(v) for v in (fx, fy, fz, tx, ty, tz)):
            raise WireError(f"sample {i} holds a non-finite value")
        out.append(WrenchSample(t, (fx, fy, fz), (tx, ty, tz)))
    return seq, out


def wrench_key(vehicle_id: str) -> str:
    return f"asv/{vehicle_id}/sensors/wrench"


__all__ = ["MAGIC", "VERSION", "WireError", "WrenchSample", "decode_batch", "encode_batch", "wrench_key"]
