"""pymavlink set-up in one place: MAVLink 2, ardupilotmega dialect (docs/protocols.md sec. 3).

Import ``mavutil`` and ``mavlink`` from here, never straight from pymavlink, so the wire
version and dialect are always set before the first connection is made.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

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
