"""The training list (rule train_list): written and read back, and every way it can be wrong
is an error that names the file and the fix."""

from __future__ import annotations

import pytest

from facedyn.errors import ResultsTableError
from facedyn.pipeline.train_list import COLUMNS, read_train_list, write_train_list


@pytest.fixture
def clips(tmp_path):
    tracks = []
    for c in ("a1", "b2", "c3"):
        p = tmp_path / c / "tracks.npz"
        p.parent.mkdir()
        p.write_bytes(c.encode() * 100)
        tracks.append(str(p))
    return ["a1", "b2", "c3"], tracks


def test_round_trip_keeps_every_clip_in_order(tmp_path, clips):
    names, tracks = clips
    out = tmp_path / "train.tsv"
    write_train_list(names, tracks, ["s1.wav", "s2.wav", "v3.mp4"], ["v1", "v2", "v3.mp4"], out)
    assert out.read_text().splitlines()[0].split("\t") == list(COLUMNS)
    got = read_train_list(out)
    assert got.clips == names and got.tracks == tracks
    assert got.sounds == ["s1.wav", "s2.wav", "v3.mp4"] and got.videos == ["v1", "v2", "v3.mp4"]


def test_paths_inside_the_working_folder_are_relative(tmp_path, clips, monkeypatch):
    names, tracks = clips
    monkeypatch.chdir(tmp_path)
    outside = str(tmp_path.parent / "elsewhere.wav")
    write_train_list(names, tracks, [outside] * 3, ["a1/v.mp4"] * 3, "train.tsv")
    got = read_train_list("train.tsv")
    assert got.tracks == [f"{c}/tracks.npz" for c in names]
    assert got.sounds == [outside] * 3 and got.videos == ["a1/v.mp4"] * 3


def test_a_missing_track_or_a_broken_list_says_to_rerun(tmp_path, clips):
    names, tracks = clips
    out = tmp_path / "train.tsv"
    write_train_list(names, tracks, tracks, tracks, out)
    (tmp_path / "a1" / "tracks.npz").unlink()
    with pytest.raises(ResultsTableError, match=r"a1/tracks.npz \(clip a1\), which is not there"):
        read_train_list(out)
    assert read_train_list(out, check=False).clips == names  # the check is what caught it
    with pytest.raises(ResultsTableError, match="cannot read the training list"):
        read_train_list(tmp_path / "nothing.tsv")
    bad = tmp_path / "bad.tsv"
    bad.write_text("clip\ttracks\n")
    with pytest.raises(ResultsTableError, match="is not a training list"):
        read_train_list(bad)
    bad.write_text("\t".join(COLUMNS) + "\na1\tx\n")
    with pytest.raises(ResultsTableError, match="line 2 does not have 4 fields"):
        read_train_list(bad)
    with pytest.raises(ResultsTableError, match="one tracks file, sound and video per clip"):
        write_train_list(names, tracks[:2], tracks, tracks, out)
