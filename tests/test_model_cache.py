"""facedyn.pipeline._common.face_model: a batch job reads its model once, and a rewritten
file is read again (never a stale model)."""

from __future__ import annotations

import os

import pytest

import facedyn.synthesis.synthesizer as synth
from facedyn.errors import ModelNotFoundError
from facedyn.pipeline import _common


@pytest.fixture
def reads(monkeypatch):
    """Every path load_face_model is called with (it returns a fresh object per call)."""
    calls: list[str] = []

    def fake(path):
        calls.append(str(path))
        return object()

    monkeypatch.setattr(synth, "load_face_model", fake)
    monkeypatch.setattr(_common, "_MODELS", {})
    return calls


def test_a_batch_reads_its_model_once(tmp_path, reads):
    p = tmp_path / "model.npz"
    p.write_bytes(b"a model")
    first = _common.face_model(p)
    assert _common.face_model(p) is first
    assert _common.face_model(str(p)) is first  # the same file by another spelling
    assert len(reads) == 1


def test_a_rewritten_model_is_read_again(tmp_path, reads):
    p = tmp_path / "model.npz"
    p.write_bytes(b"a model")
    first = _common.face_model(p)
    p.write_bytes(b"another, longer model")
    second = _common.face_model(p)
    assert second is not first and len(reads) == 2
    # the same size but a later modification time: read again too
    p.write_bytes(b"another, longer MODEL")
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert _common.face_model(p) is not second and len(reads) == 3


def test_another_model_replaces_the_cached_one(tmp_path, reads):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    a.write_bytes(b"model a")
    b.write_bytes(b"model b")
    ma, mb = _common.face_model(a), _common.face_model(b)
    assert ma is not mb and len(_common._MODELS) == 1


def test_a_missing_model_is_the_loaders_error(tmp_path, monkeypatch):
    monkeypatch.setattr(_common, "_MODELS", {})
    with pytest.raises(ModelNotFoundError, match=r"nothing\.npz"):
        _common.face_model(tmp_path / "nothing.npz")
