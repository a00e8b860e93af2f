"""The tlog's TUNNEL records (companion.io.recording.pack_tunnel) are byte for byte what
pymavlink's own ``MAVLink_tunnel_message.pack`` makes, and pymavlink reads them back; the
replay's reader of them (``unpack_tunnel``) takes exactly the packets pymavlink's ``decode``
takes, with its fields."""

from __future__ import annotations

import random

import pytest

from companion.core.mav import COMPANION_COMPID, make_mav, mavlink, setup_signing
from companion.formats.tlog import TlogReader
from companion.io.recording import (
    TUNNEL_NMEA,
    TUNNEL_NMEA_CONT,
    TUNNEL_TICK,
    Recorder,
    pack_tunnel,
    tunnel_nmea_messages,
    unpack_tunnel,
)


def _lines() -> list[bytes]:
    rng = random.Random(7)
    out = [b"", b"$", b"$HEHDT,123.4,T*2B", b"x" * 127, b"y" * 128, b"z" * 129, b"\0", b"ab\0\0",
           b"\0" * 130, bytes(range(256)), b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"]
    out += [bytes(rng.randrange(256) for _ in range(rng.randrange(300))) for _ in range(200)]
    return out


def test_tunnel_packets_equal_pymavlinks_own_for_every_length_byte_and_encoder_state():
    rng = random.Random(3)
    for line in _lines():
        for _ in range(3):
            mav = make_mav(rng.randrange(1, 256), rng.choice([COMPANION_COMPID, 1, 250]))
            mav.seq = rng.randrange(256)
            src = rng.randrange(256)
            msgs = tunnel_nmea_messages(line, src)
            mine = [pack_tunnel(mav, m.payload_type, m.target_component, bytes(m.payload[:m.payload_length]))
                    for m in msgs]
            assert mine == [m.pack(mav) for m in msgs]
            for pkt in mine:   # and pymavlink decodes it to the same fields (CRC checked)
                back = make_mav(1, 1).decode(bytearray(pkt))
                assert back.get_type() == "TUNNEL" and back.target_component == src
    tick = make_mav(1, COMPANION_COMPID)
    assert pack_tunnel(tick, TUNNEL_TICK, 0, b"") == mavlink.MAVLink_tunnel_message(0, 0, TUNNEL_TICK, 0,
                                                                                   [0] * 128).pack(tick)


def test_a_signing_encoder_goes_through_pymavlink():
    a, b = make_mav(1, COMPANION_COMPID), make_mav(1, COMPANION_COMPID)
    for m in (a, b):
        setup_signing(m, bytes(range(32)))
        m.signing.timestamp = 1234
    pkt = pack_tunnel(a, TUNNEL_NMEA, 2, b"$HEHDT,1.0,T")
    assert pkt == mavlink.MAVLink_tunnel_message(0, 2, TUNNEL_NMEA, 12, list(b"$HEHDT,1.0,T".ljust(128, b"\0"))).pack(b)
    assert pkt[2] & mavlink.MAVLINK_IFLAG_SIGNED


def test_recorded_nmea_lines_read_back_whole_with_their_source(tmp_path):
    path = tmp_path / "t.tlog"
    lines = _lines()
    with Recorder(path, sysid=7) as rec:
        for k, line in enumerate(lines):
            rec.nmea(1.7e9 + k, line, source_index=k % 3)
        rec.tick(1.7e9 + len(lines))
    got: list[tuple[int, bytes]] = []
    part = b""
    with open(path, "rb") as fh:
        reader = TlogReader(fh, make_mav(255, 190).decode)
        recs = list(reader)
    assert reader.bad_bytes == 0
    for _usec, m in recs[:-1]:
        part += bytes(m.payload[:m.payload_length])
        assert m.payload_type in (TUNNEL_NMEA, TUNNEL_NMEA_CONT) and m.get_srcSystem() == 7
        if m.payload_type == TUNNEL_NMEA:
            got.append((m.target_component, part))
            part = b""
    assert got == [(k % 3, ln.rstrip(b"\r\n")) for k, ln in enumerate(lines)]
    assert recs[-1][1].payload_type == TUNNEL_TICK


def _pymavlink_fields(pkt: bytes):
    """What the replay took from pymavlink's decode of a packet: (payload_type, target
    component, payload[:payload_length]) of one of our TUNNELs, "other" for another message
    or payload type, "error" when decode raises."""
    try:
        m = make_mav(255, 0).decode(bytearray(pkt))
    except Exception:  # noqa: BLE001 - pymavlink's MAVError and struct errors alike
        return "error"
    if m.get_type() != "TUNNEL" or m.payload_type not in (TUNNEL_NMEA, TUNNEL_NMEA_CONT, TUNNEL_TICK):
        return "other"
    return m.payload_type, m.target_component, bytes(m.payload[:m.payload_length])


def _mine(pkt: bytes):
    try:
        got = unpack_tunnel(bytearray(pkt))
    except IndexError:   # shorter than a header: the tlog reader never passes such a packet
        return "error"
    return "other-or-error" if got is None else got


@pytest.mark.parametrize("signed", [False, True])
def test_unpack_tunnel_takes_what_pymavlink_decodes_and_nothing_else(signed):
    rng = random.Random(5)
    mav = make_mav(3, COMPANION_COMPID)
    if signed:   # a signed tlog: pymavlink without the key reads it unchecked, and so do we
        setup_signing(mav, bytes(range(32)))
    pkts = []
    for line in _lines():
        pkts += [m.pack(mav) for m in tunnel_nmea_messages(line, rng.randrange(256))]
    pkts.append(mavlink.MAVLink_tunnel_message(0, 0, TUNNEL_TICK, 0, [0] * 128).pack(mav))
    pkts.append(mavlink.MAVLink_tunnel_message(1, 2, 7, 3, [1, 2, 3] + [0] * 125).pack(mav))  # not ours
    pkts.append(mavlink.MAVLink_tunnel_message(0, 1, TUNNEL_NMEA, 200, [65] * 128).pack(mav))  # length > 128
    pkts.append(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav))
    bad = []
    for pkt in pkts[:60]:   # corrupted: a flipped bit anywhere, a cut-off or a longer packet
        k = rng.randrange(len(pkt))
        bad.append(pkt[:k] + bytes([pkt[k] ^ (1 << rng.randrange(8))]) + pkt[k + 1:])
        bad.append(pkt[:-1])
        bad.append(pkt + b"x")
    n_ours = 0
    for pkt in pkts + bad:
        ref, got = _pymavlink_fields(pkt), _mine(pkt)
        if isinstance(ref, tuple):
            n_ours += 1
            assert got == ref
        else:
            assert got in ("other-or-error", ref)
    assert n_ours > len(pkts) - 5
