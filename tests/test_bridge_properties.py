"""Seeded property tests of the bridge's pure pieces: PX4 bytewise INT32 parameter encoding, setpoint
type masks, link URL parsing and the .tlog reader never failing on arbitrary bytes."""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings, strategies as st

from mavlink_bridge.errors import LinkUrlError
from mavlink_bridge.links import parse_link_url
from mavlink_bridge.params import decode_param, encode_param
from mavlink_bridge.tlog import ReadStats, read_tlog
from mavlink_bridge.types import Setpoint, mavlink

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@settings(max_examples=2000, derandomize=True)
@given(st.integers(-2**31, 2**31 - 1))
def test_int32_params_survive_px4_bytewise_encoding(v):
    wire = encode_param(v, INT32)
    # what goes on the wire is a float32 whose bytes are the int's bytes
    assert struct.pack("<f", wire) == struct.pack("<i", v) or math.isnan(wire)
    if not math.isnan(wire):
        assert decode_param(wire, INT32) == v


@settings(max_examples=500, derandomize=True)
@given(st.floats(width=32, allow_nan=False, allow_infinity=False))
def test_real32_params_are_plain_floats(v):
    assert decode_param(encode_param(v, REAL32), REAL32) == v


vec = st.one_of(st.none(), st.tuples(*[st.floats(-1e3, 1e3)] * 3))
ang = st.one_of(st.none(), st.floats(-7, 7))


@settings(max_examples=1000, derandomize=True)
@given(vec, vec, vec, ang, ang)
def test_setpoint_type_mask_says_exactly_which_fields_are_used(p, v, a, yaw, yaw_rate):
    if (p is None and v is None and a is None) or (yaw is not None and yaw_rate is not None):
        try:
            Setpoint(p, v, a, yaw, yaw_rate)
        except ValueError:
            return
        raise AssertionError("invalid setpoint accepted")
    m = Setpoint(p, v, a, yaw, yaw_rate).type_mask
    assert bool(m & 0b111) == (p is None) and bool(m & 0b111000) == (v is None)
    assert bool(m & 0b111000000) == (a is None)
    assert bool(m & 1024) == (yaw is None) and bool(m & 2048) == (yaw_rate is None)
    assert not m & 512                      # never a force setpoint


@settings(max_examples=300, derandomize=True)
@given(st.tuples(st.floats(), st.floats(), st.floats()))
def test_non_finite_setpoints_refused(p):
    if all(math.isfinite(x) for x in p):
        assert Setpoint(pos_ned_m=p).pos_ned_m == p
    else:
        try:
            Setpoint(pos_ned_m=p)
        except ValueError:
            return
        raise AssertionError("non-finite setpoint accepted")


@settings(max_examples=1000, derandomize=True)
@given(st.text(max_size=40))
def test_link_url_parser_only_raises_its_own_error(text):
    try:
        u = parse_link_url(text)
    except LinkUrlError:
        return
    assert u.scheme in ("udpin", "udpout", "tcpout", "serial")


@settings(max_examples=80, derandomize=True, deadline=None)
@given(st.binary(max_size=3000))
def test_tlog_reader_never_raises_on_garbage(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("g") / "g.tlog"
    p.write_bytes(data)
    stats = ReadStats()
    list(read_tlog(p, stats))
    assert stats.records >= 0
