"""pymavlink set-up in one place: MAVLink 2, ardupilotmega dialect (docs/protocols.md sec. 3).

Import ``mavutil`` and ``mavlink`` from here, never straight from pymavlink, so the wire
version and dialect are always set before the first connection is made.
"""

from __future__ import annotations

import hashlib
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
# mavutil loads its default dialect at import: name ours, not "all" (6 MB resident), and stop
# its unconditional import of the MAVLink 1 "all" dialect (for PyInstaller bundles; 10 MB):
# a None in sys.modules makes that import fail, which mavutil expects and passes over.
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")
_V10_ALL = "pymavlink.dialects.v10.all"
_blocked = _V10_ALL not in sys.modules
if _blocked:
    sys.modules[_V10_ALL] = None  # type: ignore[assignment]
try:
    from pymavlink import mavutil  # noqa: E402
finally:
    if _blocked and sys.modules.get(_V10_ALL, 0) is None:
        del sys.modules[_V10_ALL]   # importable again by whoever really wants it

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink

# Companion identity (docs/protocols.md sec. 2.4): the vehicle's sysid, onboard-computer compid.
COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191


def make_mav(sysid: int, compid: int):
    """A pymavlink MAVLink encoder/decoder with no file behind it (pack and parse only)."""

    class _Null:
        def write(self, _b):  # pragma: no cover - never used: we pack messages ourselves
            return None

    m = mavlink.MAVLink(_Null(), srcSystem=sysid, srcComponent=compid)
    m.robust_parsing = True
    return m


_SIGNING_EPOCH_S = 1420070400  # MAVLink 2 signing timestamps: 10 us units since 2015-01-01


def setup_signing(mav, key: bytes, allow_unsigned: bool = False, link_id: int = 0) -> None:
    """MAVLink 2 message signing on encoder/decoder ``mav`` (as pymavlink's
    ``mavfile.setup_signing``): packets it packs are signed with ``key`` (32 bytes), packets it
    parses must carry a good signature unless ``allow_unsigned`` (docs/protocols.md sec. 2)."""
    if len(key) != 32:
        raise ValueError("a MAVLink signing key is 32 bytes")
    s = mav.signing
    s.secret_key = bytes(key)
    s.sign_outgoing = True
    s.link_id = link_id & 0xFF
    s.allow_unsigned_callback = (lambda _mav, _msg_id: True) if allow_unsigned else None
    s.timestamp = int((max(time.time(), _SIGNING_EPOCH_S) - _SIGNING_EPOCH_S) * 100_000)


def load_signing_key(path: str) -> bytes:
    """The 32-byte key from a file: 64 hex digits, or a passphrase (key = its SHA-256, as
    MAVProxy's ``signing setup PASSPHRASE``). Raises ValueError with a one-line reason."""
    try:
        text = open(path, encoding="utf-8").read().strip()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read the signing key file {path}: {getattr(e, 'strerror', None) or e}") from None
    if not text:
        raise ValueError(f"the signing key file {path} is empty: write 64 hex digits or a passphrase")
    if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()
