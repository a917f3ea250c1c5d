"""`make grid` / `facedyn grid` against a local HTTP server on 127.0.0.1 serving archives made
here: a good download, a truncated one that the next run resumes with a Range request, and an
archive whose file differs from the kept sum (a clear error, nothing left as if complete)."""

from __future__ import annotations

import hashlib
import http.server
import threading
import zipfile
from pathlib import Path

import pytest

from facedyn.cli import main
from facedyn.data.grid import fetch_speaker, read_sums
from facedyn.errors import ChecksumError, DownloadError

CLIPS = {"bbaf2n": b"video one " * 500, "bgaa1a": b"video two " * 700}


class _Handler(http.server.BaseHTTPRequestHandler):
    """Serves ``server.files``; honours ``Range: bytes=N-``; can cut a response short."""

    def do_GET(self):
        name = self.path.split("?")[0].rsplit("/", 1)[-1]
        data = self.server.files.get(name)
        self.server.log.append((name, self.headers.get("Range")))
        if data is None:
            self.send_error(404)
            return
        start = 0
        rng = self.headers.get("Range")
        if rng:
            start = int(rng.removeprefix("bytes=").split("-")[0])
            if start >= len(data):
                self.send_error(416)
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        else:
            self.send_response(200)
        self.send_header("Content-Length", str(len(data) - start))
        self.end_headers()
        body = data[start:]
        cut = self.server.cut.pop(name, None)
        self.wfile.write(body[:cut] if cut is not None else body)

    def log_message(self, *args):
        pass


@pytest.fixture
def server():
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    httpd.files, httpd.cut, httpd.log = {}, {}, []
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield httpd
    httpd.shutdown()
    httpd.server_close()


def _zip(entries: dict[str, bytes]) -> bytes:
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return buf.getvalue()


def _corpus(server, tmp_path: Path, tamper: bool = False) -> tuple[str, Path]:
    """s1.zip + alignments.zip on the server, the sums of the true files in a sums file."""
    video = {f"s1/{k}.mpg": v for k, v in CLIPS.items()}
    align = {f"alignments/s1/{k}.align": f"0 100 sil\n100 200 {k}\n".encode() for k in CLIPS}
    align["alignments/s2/other.align"] = b"not s1\n"
    sums = tmp_path / "s1.sha256"
    lines = [
        f"{hashlib.sha256(v).hexdigest()}  {Path(k).name}"
        for k, v in {**video, **align}.items()
        if "/s1/" in f"/{k}"
    ]
    sums.write_text("\n".join(lines[:-1]) + "\n")  # the last .align has no kept sum
    if tamper:
        video["s1/bbaf2n.mpg"] = b"not the published bytes"
    server.files.update({"s1.zip": _zip(video), "alignments.zip": _zip(align)})
    return f"http://127.0.0.1:{server.server_address[1]}/records/3625687/files", sums


def test_good_download_lands_where_grid_yaml_reads_and_says_what_is_unverified(server, tmp_path):
    url, sums = _corpus(server, tmp_path)
    dest = tmp_path / "data" / "grid"
    report = fetch_speaker("s1", dest, url=url, sums=sums)
    folder = dest / "s1"
    assert sorted(p.name for p in folder.glob("*.mpg")) == ["bbaf2n.mpg", "bgaa1a.mpg"]
    assert (folder / "bbaf2n.mpg").read_bytes() == CLIPS["bbaf2n"]
    assert not (folder / "other.align").exists()  # speaker s2's file is not unpacked
    assert report.verified == 3 and report.unverified == ("bgaa1a.align",)
    assert (folder / "UNVERIFIED.txt").read_text().splitlines()[-1] == "bgaa1a.align"
    assert "1 more files have no kept sum and were kept unverified" in report.summary()
    assert not list(dest.rglob("*.part"))
    # a second run downloads nothing
    n = len(server.log)
    fetch_speaker("s1", dest, url=url, sums=sums)
    assert len(server.log) == n


def test_truncated_download_is_kept_as_part_and_resumed_with_range(server, tmp_path):
    url, sums = _corpus(server, tmp_path)
    dest = tmp_path / "grid"
    size = len(server.files["s1.zip"])
    server.cut["s1.zip"] = size // 3
    with pytest.raises(DownloadError, match=r"truncated.*run the same command again to resume"):
        fetch_speaker("s1", dest, url=url, sums=sums)
    part = dest / "s1.zip.part"
    assert part.stat().st_size == size // 3 and not (dest / "s1.zip").exists()
    assert not (dest / "s1").exists()  # nothing unpacked from a partial archive
    fetch_speaker("s1", dest, url=url, sums=sums)
    assert ("s1.zip", f"bytes={size // 3}-") in server.log
    assert (dest / "s1.zip").read_bytes() == server.files["s1.zip"]
    assert (dest / "s1" / "bgaa1a.mpg").read_bytes() == CLIPS["bgaa1a"]


def test_bad_checksum_is_a_clear_error_and_leaves_no_file_as_if_complete(server, tmp_path, capsys):
    url, sums = _corpus(server, tmp_path, tamper=True)
    dest = tmp_path / "grid"
    argv = ["grid", "--speaker", "s1", "--dest", str(dest), "--url", url, "--sums", str(sums)]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "bbaf2n.mpg" in err and "differ from the sums kept in the repository" in err
    folder = dest / "s1"
    assert not (folder / "bbaf2n.mpg").exists()
    assert (folder / "bgaa1a.mpg").read_bytes() == CLIPS["bgaa1a"]  # the good one is checked
    assert not list(folder.glob(".*"))  # no temporary file left


def test_unreachable_url_names_it_and_the_fix(tmp_path):
    url = "http://127.0.0.1:9/nothing"
    sums = tmp_path / "s.sha256"
    sums.write_text(f"{'0' * 64}  a.mpg\n")
    with pytest.raises(DownloadError, match=r"cannot be reached.*--url"):
        fetch_speaker("s1", tmp_path / "grid", url=url, sums=sums)


def test_kept_s1_sums_cover_the_240_shared_sentences():
    sums = read_sums(Path(__file__).resolve().parents[1] / "data" / "grid" / "s1.sha256")
    assert sum(n.endswith(".mpg") for n in sums) == 240
    assert sum(n.endswith(".align") for n in sums) == 240


def test_local_copy_is_checked_and_linked(grid_dir, tmp_path):
    report = fetch_speaker("s1", tmp_path / "grid", local=grid_dir)
    assert report.verified == 480
    assert (tmp_path / "grid" / "s1").resolve() == grid_dir.resolve()


def test_local_copy_with_a_changed_file_fails(tmp_path):
    local = tmp_path / "copy"
    local.mkdir()
    (local / "a.mpg").write_bytes(b"x")
    sums = tmp_path / "s.sha256"
    sums.write_text(f"{hashlib.sha256(b'y').hexdigest()}  a.mpg\n")
    with pytest.raises(ChecksumError, match=r"a\.mpg \(sha256 differs\)"):
        fetch_speaker("s1", tmp_path / "grid", sums=sums, local=local)
