"""The identified model on disk: the warm start of the next run of the same ship (Pollard 2003
ch. V: identification takes minutes of manoeuvring, so a learned model is precious).

Rules:

- written atomically (write, fsync, rename): a crash mid-write leaves the previous file whole;
- the model a run started from (or, with ``--fresh``, ignored) is kept as a dated generation
  ``<name>.<UTC time>.json`` before this run first replaces it (at most ``keep`` generations);
- with ``--fresh`` the new model goes to ``<name>.fresh.json`` until it has converged (when
  there is an old model to protect): a short fresh run never replaces a long-trained model;
- a model that ever produced a non-finite or diverging prediction is never saved
  (``Pipeline.model_poisoned``); an unreadable or foreign file is dropped with one line;
- saved periodically (the live loop's timer), soon after the first convergence, on SIGHUP
  (:meth:`ModelStore.request_save`) and at exit.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import shutil
import time
from pathlib import Path

log = logging.getLogger("companion")

FIRST_CONVERGED_DELAY_S = 5.0


def default_model_file(identity: str) -> Path:
    """``identity``: ``companion.app.config.vessel_identity``."""
    base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in identity) or "ship"
    return base / "companion" / f"model-{safe}.json"


def save_model_atomic(path: Path, state: dict) -> None:
    """Write-then-rename: a crash mid-write leaves the previous model intact."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(state, f, allow_nan=True)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def load_model(path: Path) -> dict | None:
    """The saved model state, or None (absent; unreadable or empty: said in one line)."""
    try:
        raw = path.read_bytes()
        state = json.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        log.warning("saved model %s unreadable (%s): starting fresh", path, e)
        return None
    if not isinstance(state, dict) or not state:
        log.warning("saved model %s holds no model: starting fresh", path)
        return None
    log.info("warm start from %s (sha256 %s)", path, hashlib.sha256(raw).hexdigest()[:16])
    return state


def _converged(pipe) -> bool:
    m = pipe.model
    return bool(m is not None and (getattr(m, "converged", False) or getattr(m, "usable", False)))


class ModelStore:
    """Where and when the live run saves its model (see the module docstring)."""

    def __init__(self, path: Path, fresh: bool = False, keep: int = 5) -> None:
        self.path = Path(path)
        self.fresh = fresh
        self.keep = keep
        self.candidate = self.path.with_name(self.path.stem + ".fresh" + self.path.suffix)
        self._protect = fresh and self.path.exists()   # an old model a fresh run must not replace
        self._kept_generation = False
        self._save_at = math.inf          # a save asked for (first convergence, SIGHUP)
        self._saw_converged = False
        self.saves = 0
        self.last_target: Path | None = None
        self.not_saved_why = "not saved yet"   # why the last save wrote nothing (the exit line says it)
        self._refused_told = False

    def load(self) -> dict | None:
        """The warm-start state (None with ``fresh``: the old file stays untouched)."""
        if self.fresh:
            if self.path.exists():
                log.info("--fresh: %s is kept until the new model has converged (new one in %s)",
                         self.path, self.candidate)
            return None
        return load_model(self.path)

    def request_save(self) -> None:
        """Save at the next chance (SIGHUP: safe to call from a signal handler)."""
        self._save_at = -math.inf

    def due(self, pipe, now_s: float) -> bool:
        """A save was asked for, or the model converged for the first time a moment ago."""
        if not self._saw_converged and _converged(pipe):
            self._saw_converged = True
            self._save_at = min(self._save_at, now_s + FIRST_CONVERGED_DELAY_S)
        return now_s >= self._save_at

    def _keep_generation(self) -> None:
        """Before this run first replaces the file: keep the old one as a dated generation."""
        if self._kept_generation or not self.path.exists():
            self._kept_generation = True
            return
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(self.path.stat().st_mtime))
        gen = self.path.with_name(f"{self.path.stem}.{stamp}{self.path.suffix}")
        try:
            if not gen.exists():
                shutil.copy2(self.path, gen)   # a copy: the file itself is replaced atomically
            gens = sorted(self.path.parent.glob(f"{self.path.stem}.2*{self.path.suffix}"))
            for old in gens[:-self.keep] if self.keep > 0 else gens:
                old.unlink()
        except OSError as e:
            log.warning("cannot keep the previous model %s as a generation: %s", self.path, e)
        self._kept_generation = True

    def save(self, pipe, reason: str = "periodic") -> bool:
        """Save if worth it; True when written. Never raises (a failure is logged)."""
        self._save_at = math.inf
        if pipe.ident is None or pipe.n_states == 0 or getattr(pipe.ident, "n_updates", 1) == 0:
            self.not_saved_why = "nothing identified"
            return False
        why = getattr(pipe.ident, "not_saveable", None) or (
            "a non-finite prediction" if getattr(pipe, "model_poisoned", False) else None)
        if why:
            self.not_saved_why = why
            if not self._refused_told:
                self._refused_told = True
                log.warning("model not saved (%s); %s keeps the previous model", why, self.path)
            return False
        target = self.path
        if self._protect and not _converged(pipe):
            target = self.candidate
        else:
            self._protect = False   # converged once: from now on it is the ship's model
        try:
            state = pipe.ident.to_dict()
            if target == self.path:
                self._keep_generation()
            save_model_atomic(target, state)
            if target == self.path and self.fresh and self.candidate.exists():
                self.candidate.unlink()
        except (OSError, ValueError, TypeError) as e:
            log.warning("cannot save the model to %s (%s): %s", target, reason, e)
            self.not_saved_why = f"cannot write {target}"
            return False
        self.saves += 1
        self.last_target = target
        log.debug("model saved to %s (%s)", target, reason)
        return True


__all__ = ["ModelStore", "default_model_file", "load_model", "save_model_atomic"]
