"""Seeded property tests of the bridge's pure pieces: link URL parsing and the .tlog reader never failing on
arbitrary bytes.  (The parameter and setpoint codecs the bridge uses are tested in tests/test_asv_common.py.)"""

from __future__ import annotations

from hypothesis import given, settings, strategies as st

from mavlink_bridge.errors import LinkUrlError
from mavlink_bridge.links import parse_link_url
from mavlink_bridge.tlog import ReadStats, read_tlog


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
