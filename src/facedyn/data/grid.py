"""Get one speaker of the GRID audio-visual corpus, checked file by file.

The corpus's public record (M. Cooke, J. Barker, S. Cunningham, X. Shao, doi
10.5281/zenodo.3625687, CC BY 4.0) holds one ``sN.zip`` per speaker (the ``.mpg`` videos with
their sound track, under ``sN/``) and ``alignments.zip`` (word timings, under
``alignments/sN/*.align``). :func:`fetch_speaker`

1. downloads both archives into ``DEST/`` (``DEST/sN.zip``, ``DEST/alignments.zip``), resuming a
   partial download with an HTTP ``Range`` request (the partial file is ``*.part``; it gets the
   final name only when its length matches the server's);
2. unpacks the speaker's ``.mpg`` and ``.align`` files into ``DEST/sN/`` (where
   ``config/grid.yaml`` reads them), each first under a temporary name;
3. checks every unpacked file against the SHA-256 sums kept in the repository
   (``data/grid/sN.sha256``). A file whose sum differs is deleted and the command fails naming
   it, so nothing wrong is left under a final name. A file the sums do not cover (the kept s1
   sums cover the 240 sentences the project was developed on, not all 1000) is kept, checked
   only by the archive's CRC, and listed in ``DEST/sN/UNVERIFIED.txt``. A file the sums name but
   the archives lack is an error.

With ``local=DIR`` (a copy already on disk, e.g. ``../shared/data/grid/s1``) nothing is
downloaded: every file the sums name is checked in ``DIR`` and ``DEST/sN`` becomes a link to it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import urllib.error
import urllib.request
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from facedyn._progress import Progress, get_logger
from facedyn.errors import ChecksumError, DownloadError

__all__ = ["DEFAULT_URL", "FetchReport", "download", "fetch_speaker", "read_sums"]

#: Files of the corpus record (doi 10.5281/zenodo.3625687); ``{url}/{name}?download=1``.
DEFAULT_URL = "https://zenodo.org/records/3625687/files"
#: Sums kept in the repository, one file per speaker.
SUMS_DIR = Path(__file__).resolve().parents[3] / "data" / "grid"
_CHUNK = 1 << 20
_log = get_logger("grid")


@dataclass(frozen=True)
class FetchReport:
    """What :func:`fetch_speaker` did.

    Attributes
    ----------
    folder : Path
        ``DEST/sN``, the clips.
    verified : int
        Files whose SHA-256 matched the kept sum.
    unverified : tuple of str
        Files kept that the sums do not cover (listed in ``UNVERIFIED.txt``).
    downloaded : tuple of str
        Archives fetched (or resumed) by this call.
    """

    folder: Path
    verified: int
    unverified: tuple[str, ...] = ()
    downloaded: tuple[str, ...] = field(default=())

    def summary(self) -> str:
        """One paragraph for people."""
        text = f"{self.folder}: {self.verified} files match their SHA-256 sums"
        if self.unverified:
            text += (
                f"; {len(self.unverified)} more files have no kept sum and were kept unverified "
                f"(only the archive's CRC checked them), listed in {self.folder / 'UNVERIFIED.txt'}"
            )
        return text + "."


def read_sums(path: str | os.PathLike[str]) -> dict[str, str]:
    """``{file name: sha256 hex}`` from a ``sha256sum``-style file (``HEX  NAME`` lines)."""
    p = Path(path)
    if not p.is_file():
        raise DownloadError(f"no SHA-256 sums at {p}: give --sums FILE (lines 'HEX  NAME').")
    sums = {}
    for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 2 or len(parts[0]) != 64:
            raise DownloadError(f"{p}, line {i}: expected 'SHA256HEX  NAME', got {line!r}.")
        sums[parts[1].lstrip("*")] = parts[0].lower()
    return sums


def download(url: str, dest: str | os.PathLike[str], timeout: float = 60.0) -> bool:
    """Download ``url`` to ``dest``, resuming ``dest.part`` with an HTTP Range request.

    Returns False if ``dest`` already exists (nothing to do), True after a download.

    Raises
    ------
    DownloadError
        The server cannot be reached or answers with an error, or the connection ended before
        the announced length (the partial file is kept: run again to resume).
    """
    final = Path(dest)
    if final.is_file():
        return False
    final.parent.mkdir(parents=True, exist_ok=True)
    part = final.with_name(final.name + ".part")
    have = part.stat().st_size if part.is_file() else 0
    request = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
    try:
        response = urllib.request.urlopen(request, timeout=timeout)
    except urllib.error.HTTPError as exc:
        if exc.code == 416 and have:  # nothing after `have`: the part file is complete
            os.replace(part, final)
            return True
        raise DownloadError(f"{url}: HTTP {exc.code} {exc.reason}; check --url.") from exc
    except (urllib.error.URLError, OSError) as exc:
        raise DownloadError(
            f"{url} cannot be reached ({exc}); check the network or give --url (GRID_URL=) "
            "a mirror of the record's files."
        ) from exc
    with response:
        resumed = have > 0 and response.status == 206
        start = have if resumed else 0
        length = response.headers.get("Content-Length")
        total = start + int(length) if length is not None else None
        got = start
        with (
            open(part, "ab" if resumed else "wb") as fh,
            Progress(total, f"download {final.name}", unit="B") as bar,
        ):
            bar.update(start)
            try:
                while chunk := response.read(_CHUNK):
                    fh.write(chunk)
                    got += len(chunk)
                    bar.update(len(chunk))
            except (OSError, urllib.error.URLError) as exc:
                raise DownloadError(
                    f"{url}: the connection broke after {got} bytes ({exc}); run the same "
                    "command again to resume."
                ) from exc
    if total is not None and got != total:
        raise DownloadError(
            f"{url}: got {got} of {total} bytes (truncated); {part} is kept, run the same "
            "command again to resume."
        )
    os.replace(part, final)
    return True


def _members(archive: Path, speaker: str, suffix: str) -> list[zipfile.ZipInfo]:
    try:
        z = zipfile.ZipFile(archive)
    except zipfile.BadZipFile as exc:
        raise DownloadError(
            f"{archive} is not a zip archive ({exc}); delete it and run again to download it anew."
        ) from exc
    with z:
        return [
            m
            for m in z.infolist()
            if not m.is_dir()
            and m.filename.endswith(suffix)
            and f"/{speaker}/" in f"/{m.filename}"
            and not Path(m.filename).name.startswith(".")
            and "__MACOSX" not in m.filename
        ]


def _unpack(archive: Path, members: list[zipfile.ZipInfo], folder: Path, sums: dict[str, str]):
    """Unpack, hash and check every member; return (verified, unverified, bad) names."""
    verified, unverified, bad = [], [], []
    with zipfile.ZipFile(archive) as z:
        for m in members:
            name = Path(m.filename).name
            final = folder / name
            tmp = folder / f".{name}.part"
            h = hashlib.sha256()
            try:
                with z.open(m) as src, open(tmp, "wb") as dst:
                    while chunk := src.read(_CHUNK):
                        h.update(chunk)
                        dst.write(chunk)
            except (zipfile.BadZipFile, OSError) as exc:  # a CRC error reads as BadZipFile
                tmp.unlink(missing_ok=True)
                raise DownloadError(
                    f"{archive}: {m.filename} cannot be unpacked ({exc}); delete {archive} and "
                    "run again to download it anew."
                ) from exc
            want = sums.get(name)
            if want is not None and h.hexdigest() != want:
                tmp.unlink()
                bad.append(f"{name} (sha256 {h.hexdigest()}, kept sum {want})")
                continue
            os.replace(tmp, final)
            (verified if want is not None else unverified).append(name)
    return verified, unverified, bad


def _check_local(local: Path, sums: dict[str, str]) -> int:
    bad = []
    for name, want in sorted(sums.items()):
        p = local / name
        if not p.is_file():
            bad.append(f"{name} (missing)")
            continue
        with open(p, "rb") as fh:
            if hashlib.file_digest(fh, "sha256").hexdigest() != want:
                bad.append(f"{name} (sha256 differs)")
    if bad:
        raise ChecksumError(f"{local}: {len(bad)} files fail their kept sums: {', '.join(bad)}.")
    return len(sums)


def fetch_speaker(
    speaker: str,
    dest: str | os.PathLike[str],
    *,
    url: str = DEFAULT_URL,
    sums: str | os.PathLike[str] | None = None,
    local: str | os.PathLike[str] | None = None,
) -> FetchReport:
    """Download, unpack and check one GRID speaker into ``dest/speaker`` (module docstring).

    Parameters
    ----------
    speaker : str
        ``s1`` ... ``s34``.
    dest : path
        Folder of the archives and of ``speaker/``.
    url : str
        Base URL of the record's files (``{url}/{name}?download=1`` is fetched); a mirror or a
        local server works the same.
    sums : path, optional
        Kept SHA-256 sums (default ``data/grid/{speaker}.sha256`` of the repository).
    local : path, optional
        A copy on disk to check and link instead of downloading.

    Raises
    ------
    DownloadError
        Unreachable URL, truncated download (run again to resume), a corrupt archive, or files
        the sums name that the archives lack.
    ChecksumError
        An unpacked (or local) file differs from its kept sum; it is not left in ``dest``.
    """
    dest = Path(dest)
    sums_map = read_sums(sums if sums is not None else SUMS_DIR / f"{speaker}.sha256")
    folder = dest / speaker
    if local is not None:
        n = _check_local(Path(local).resolve(), sums_map)
        if folder.is_symlink() or not folder.exists():
            with contextlib.suppress(FileNotFoundError):
                folder.unlink()
            dest.mkdir(parents=True, exist_ok=True)
            folder.symlink_to(Path(local).resolve(), target_is_directory=True)
        return FetchReport(folder=folder, verified=n)
    archives = {"video": f"{speaker}.zip", "align": "alignments.zip"}
    downloaded = []
    for name in archives.values():
        if download(f"{url.rstrip('/')}/{name}?download=1", dest / name):
            downloaded.append(name)
    folder.mkdir(parents=True, exist_ok=True)
    verified, unverified, bad = [], [], []
    for name, suffix in ((archives["video"], ".mpg"), (archives["align"], ".align")):
        members = _members(dest / name, speaker, suffix)
        v, u, b = _unpack(dest / name, members, folder, sums_map)
        verified += v
        unverified += u
        bad += b
    if bad:
        raise ChecksumError(
            f"{len(bad)} unpacked files differ from the sums kept in the repository and were "
            f"removed from {folder}: {'; '.join(bad)}. The archive is not the published one: "
            "delete it and download again (or check --url)."
        )
    missing = sorted(set(sums_map) - set(verified))
    if missing:
        raise DownloadError(
            f"the archives lack {len(missing)} files the kept sums name (e.g. {missing[0]}); "
            "they are not the record's archives of this speaker: check --url and --speaker."
        )
    listing = folder / "UNVERIFIED.txt"
    if unverified:
        listing.write_text(
            "# Files unpacked from the archives that data/grid/*.sha256 has no sum for\n"
            "# (checked only by the archive's CRC):\n" + "\n".join(sorted(unverified)) + "\n"
        )
    else:
        listing.unlink(missing_ok=True)
    report = FetchReport(folder, len(verified), tuple(sorted(unverified)), tuple(downloaded))
    _log.info("%s", report.summary())
    return report
