"""The model file is precious (companion.app.model_store): a fresh run does not replace a
trained model before its own has converged, the replaced one is kept as a dated generation,
a poisoned model is never written, a failed write leaves the old file whole."""

import json
import os

import pytest

from companion.app.model_store import ModelStore


class _Ident:
    def __init__(self, n):
        self.n_updates = n
        self.not_saveable = ""

    def to_dict(self):
        return {"version": 1, "n_updates": self.n_updates}


class _Model:
    def __init__(self, converged):
        self.converged = converged
        self.usable = False


class _Pipe:
    def __init__(self, n, converged=False, poisoned=False):
        self.ident = _Ident(n)
        self.n_states = n
        self.model = _Model(converged)
        self.model_poisoned = poisoned


def _n(path):
    return json.loads(path.read_text())["n_updates"]


def test_fresh_keeps_the_trained_model_until_the_new_one_converges(tmp_path):
    path = tmp_path / "model-x.json"
    path.write_text(json.dumps({"version": 1, "n_updates": 7897}))
    store = ModelStore(path, fresh=True)
    assert store.load() is None and _n(path) == 7897       # fresh: not loaded, untouched
    assert store.save(_Pipe(50))
    assert _n(path) == 7897 and _n(store.candidate) == 50    # the short run went aside
    pipe = _Pipe(3000, converged=True)
    assert store.due(pipe, 100.0) is False and store.due(pipe, 105.0) is True  # soon after converging
    assert store.save(pipe)
    assert _n(path) == 3000 and not store.candidate.exists()
    gens = sorted(tmp_path.glob("model-x.2*.json"))
    assert len(gens) == 1 and _n(gens[0]) == 7897            # the old one kept, dated
    assert store.save(_Pipe(3100))                            # converged once: the ship's model now
    assert _n(path) == 3100 and len(sorted(tmp_path.glob("model-x.2*.json"))) == 1


def test_a_poisoned_model_is_never_saved_and_sighup_asks_for_a_save(tmp_path):
    path = tmp_path / "m.json"
    store = ModelStore(path)
    assert not store.save(_Pipe(100, poisoned=True)) and not path.exists()
    diverged = _Pipe(100)
    diverged.ident.not_saveable = "made a diverging prediction"   # the identifier's own verdict
    assert not store.save(diverged) and not path.exists()
    store.request_save()
    assert store.due(_Pipe(100), 0.0)
    assert store.save(_Pipe(100)) and _n(path) == 100
    assert not store.due(_Pipe(100), 1.0)


def test_generations_are_bounded_and_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "m.json"
    for k in range(8):
        path.write_text(json.dumps({"version": 1, "n_updates": k}))
        os.utime(path, (1e9 + 3600 * k, 1e9 + 3600 * k))
        assert ModelStore(path, keep=5).save(_Pipe(100 + k))
    assert len(list(tmp_path.glob("m.2*.json"))) == 5
    path.write_text(json.dumps({"version": 1, "n_updates": 1}))
    store = ModelStore(path)

    class _Bad(_Ident):
        def to_dict(self):
            return {"x": object()}   # not JSON: the write fails half way

    pipe = _Pipe(5)
    pipe.ident = _Bad(5)
    assert not store.save(pipe)
    assert _n(path) == 1 and not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("text", ["", "{", "[]", "{}"])
def test_an_unreadable_model_file_is_a_one_line_fresh_start(tmp_path, caplog, text):
    path = tmp_path / "m.json"
    path.write_text(text)
    assert ModelStore(path).load() is None
    assert len([r for r in caplog.records if r.levelname == "WARNING"]) == 1
