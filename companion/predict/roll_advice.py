"""Roll-limited rudder advice (docs/outputs.md "Rudder advice"; Pollard 2003 sec. VI: the
largest rudder that keeps the roll under a limit).

For a user roll limit (``[predict] roll_limit_deg``: cargo, passengers) the largest rudder
angle to each side whose predicted max roll over the horizon, *upper corridor bound*
(companion.predict.corridor), stays under the limit, with the present engine order held. The
candidates (midships and ``steps`` per side up to the rudder limit) run as one ensemble batch; the
advice is the largest candidate below which every smaller one passes too (a roll that first
passes, then fails, then passes again is not trusted beyond the first failure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.units import DEG
from companion.predict.corridor import OrderSchedule, roll_bias


@dataclass(frozen=True)
class RudderAdvice:
    """Largest rudder magnitude (deg, >= 0) to port and to starboard that keeps the upper
    max-roll bound under ``limit_deg``; ``NONE_SAFE`` (-1) when not even midships does; nan
    when not known (no usable model)."""

    t_s: float
    limit_deg: float
    port_deg: float
    stbd_deg: float


NO_ADVICE = RudderAdvice(math.nan, math.nan, math.nan, math.nan)
NONE_SAFE = -1.0   # even midships the upper max-roll bound reaches the limit (already heeled)


def advise(stage, state, model, ident, current, rudder_rate_radps: float, limit_deg: float,
           steps: int = 7) -> RudderAdvice:
    """Rudder advice from ``state`` (``stage`` a ``companion.predict.corridor.Corridor``); not
    known (nan) for a boat steered by differential thrust: it has no rudder to advise."""
    if state.steering == "diff_thrust":
        return RudderAdvice(state.t_s, limit_deg, math.nan, math.nan)
    pcfg = stage.pcfg
    n_rud = max(1, len(state.rudders_rad))
    lim = pcfg.rudder_limit_deg
    mags = np.linspace(0.0, lim, steps + 1)        # midships first: is any rudder safe at all?
    cands = [(-m, 0) for m in mags] + [(m, 1) for m in mags]
    scheds = [OrderSchedule(((0.0, a * DEG * n_rud, math.nan),)) for a, _ in cands]
    res = stage.run(state, model, ident, current, scheds, rudder_rate_radps)
    if res is None:
        return RudderAdvice(state.t_s, limit_deg, math.nan, math.nan)
    sp, run = res
    pb = roll_bias(model, pcfg)
    phi = np.degrees(run.phi_rad[:, 0, :] - pb)           # nominal member per candidate
    t_off = sp.t_s
    ok = {0: [], 1: []}
    for j, (_, side) in enumerate(cands):
        nom = (max(0.0, -float(np.min(phi[j]))), max(0.0, float(np.max(phi[j]))))
        cr = stage.calibrate(sp, j, t_off, nom, float(phi[j, 0]))
        if not cr.roll_known:
            ok[side].append(False)
            continue
        ok[side].append(max(cr.roll_port_deg[1], cr.roll_stbd_deg[1]) < limit_deg)
    out = []
    for side in (0, 1):
        best = NONE_SAFE
        for m, good in zip(mags, ok[side]):
            if not good:
                break
            best = float(m)
        out.append(best)
    return RudderAdvice(state.t_s, limit_deg, out[0], out[1])

