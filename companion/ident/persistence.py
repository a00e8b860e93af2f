"""The model file: the identifier's estimates for the next run's warm start
(docs/design.md sec. 5; Pollard 2003 sec. V.B: a warm start skips the initial transient).

The file records what the estimates mean: the model ``structure`` (kind, terms, bias columns,
surge form, L, U0, h), and the ``vessel`` identity string the application passes in. A warm
start into another structure, scale or vessel would read one ship's parameters as another's,
so it is refused: the identifier starts fresh and ``Identifier.warm_start`` says why in one
line ("refused: ...").
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, fields
from typing import TYPE_CHECKING

from companion.ident.els import MisoEstimator
from companion.ident.model import STRUCTURES

if TYPE_CHECKING:
    from companion.ident.identify import IdentConfig, Identifier

VERSION = 2


def identifier_to_dict(ident: Identifier) -> dict:
    d = {"version": VERSION, "vessel": ident.vessel, "structure": asdict(ident.structure),
         "cfg": asdict(ident.cfg), "t_s": ident.t_s, "n_updates": ident.n_updates,
         "lateral": [e.to_dict() for e in ident.est]}
    if ident.surge_est is not None:
        d["surge"] = ident.surge_est.to_dict()
    return d


def _close(a, b) -> bool:
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-9)
    except (TypeError, ValueError):
        return False


def mismatch(d: dict, ident: Identifier, vessel: str) -> str:
    """Why the model file ``d`` cannot warm-start ``ident`` ("" if it can)."""
    if not isinstance(d, dict):
        return "not a model file"
    if d.get("version") != VERSION or not isinstance(d.get("structure"), dict):
        return f"model file version {d.get('version')!r}, expected {VERSION} (re-identify)"
    stored_vessel = str(d.get("vessel", ""))
    if stored_vessel and vessel and stored_vessel != vessel:
        return f"model file is for vessel {stored_vessel!r}, this is {vessel!r}"
    st, have = d["structure"], asdict(ident.structure)
    for key in ("length_m", "u0_mps", "h_s", "n_ref_rpm"):
        if not _close(st.get(key), have[key]):
            return f"model file has {key} = {st.get(key)!r}, this ship {have[key]!r}"
    for key in ("kind", "terms", "bias", "surge", "surge_terms", "roll_row"):
        a, b = st.get(key), have[key]
        if (list(a) if isinstance(a, (list, tuple)) else a) != (list(b) if isinstance(b, tuple) else b):
            return f"model file has {key} {a!r}, configured {b!r}"
    lat = d.get("lateral")
    if not isinstance(lat, list) or len(lat) != len(ident.est) \
            or any(not isinstance(ld, dict) or ld.get("n_base") != e.n_base for ld, e in zip(lat, ident.est)):
        return "model file's lateral estimators do not match the structure"
    if ident.surge_est is not None and (not isinstance(d.get("surge"), dict)
                                        or d["surge"].get("n_base") != ident.surge_est.n_base):
        return "model file's surge estimator does not match the structure"
    return ""


def identifier_from_dict(cls, d: dict, cfg: IdentConfig | None, vessel: str) -> Identifier:
    """Warm start (``Identifier.from_dict``); the configuration ``cfg`` wins for the
    estimator settings (forgetting etc.), the structure must match the file's."""
    if cfg is None:
        from companion.ident.identify import IdentConfig
        known = {f.name for f in fields(IdentConfig)}
        stored = d.get("cfg", {}) if isinstance(d, dict) else {}
        cfg = IdentConfig(**{k: v for k, v in stored.items() if k in known})
    st = d.get("structure") if isinstance(d, dict) else None
    n_ref = st.get("n_ref_rpm") if isinstance(st, dict) else None
    if cfg.n_ref_rpm is None and isinstance(n_ref, (int, float)) and math.isfinite(n_ref) and n_ref > 0:
        cfg = dataclasses.replace(cfg, n_ref_rpm=float(n_ref))   # the model's own |n|n scale (learned)
    ident = cls(cfg, vessel=vessel)
    # a model saved while the sensors supported a poorer structure (no roll sensor) warm-starts
    # that structure; the identifier moves up when the sensors allow
    # (and a constant-shaft surge saved without shaft-speed data, the same; it moves back to
    # the thrust form when a shaft speed comes)
    stored = st.get("kind") if isinstance(st, dict) else None
    stored_surge = st.get("surge") if isinstance(st, dict) else None
    order = list(STRUCTURES)
    down = stored in order and stored != cfg.model and order.index(stored) < order.index(cfg.model)
    down_surge = stored_surge == "constant_shaft" and cfg.surge == "nonlinear"
    if down or down_surge:
        ident = cls(dataclasses.replace(cfg, model=stored if down else cfg.model,
                                        surge=stored_surge if down_surge else cfg.surge),
                    vessel=vessel, richest=cfg.model, richest_surge=cfg.surge)
        if down:
            ident.structure_reason = "as saved"
        if down_surge:
            ident.surge_reason = "as saved"
    why = mismatch(d, ident, vessel)
    if why:
        ident.warm_start = f"refused: {why}"
        return ident
    try:
        est = [MisoEstimator.from_dict(ld, ident.cfg.lateral_els()) for ld in d["lateral"]]
        surge = MisoEstimator.from_dict(d["surge"], ident.cfg.surge_els()) if ident.surge_est is not None else None
        n_updates = int(d.get("n_updates", 0))
    except (KeyError, TypeError, ValueError) as e:
        ident.warm_start = f"refused: unreadable model file ({e})"
        return ident
    ident.est = est
    if surge is not None:
        ident.surge_est = surge
    ident.n_updates = n_updates
    ident.warm_start = f"accepted ({n_updates} updates)"
    return ident
