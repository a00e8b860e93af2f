"""What the processing chain (companion.engine.pipeline) hands to the sinks: one typed record
per kind of event, each with the estimator time ``t_s`` (input time base, UNIX s) it belongs
to. Sinks dispatch on the type (``match``), never on strings (docs/architecture.md)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # annotations only: core imports no higher layer at run time
    from companion.core.state import ShipState
    from companion.formats.predictions import Prediction


@dataclass(frozen=True, slots=True)
class StateEvent:
    """One pre-filtered state on the estimator grid."""

    t_s: float
    state: ShipState


@dataclass(frozen=True, slots=True)
class ParamsEvent:
    """The identified parameters (one row of the params CSV: name -> value)."""

    t_s: float
    params: dict[str, float]


@dataclass(frozen=True, slots=True)
class PredictionEvent:
    """A published prediction (path, max roll, current)."""

    t_s: float
    prediction: Prediction


@dataclass(frozen=True, slots=True)
class StatusEvent:
    """A change worth telling the bridge (heading or position lost / back ...): logged and
    sent as STATUSTEXT, a warning when ``warning``."""

    t_s: float
    text: str
    warning: bool = False


@dataclass(frozen=True, slots=True)
class TrialEvent:
    """The answer to a ground station's trial-manoeuvre request (companion.predict.trial)."""

    t_s: float
    answer: object  # companion.predict.trial.TrialAnswer (not imported: core stays below predict)


Event = StateEvent | ParamsEvent | PredictionEvent | StatusEvent | TrialEvent

__all__ = ["Event", "ParamsEvent", "PredictionEvent", "StateEvent", "StatusEvent", "TrialEvent"]
