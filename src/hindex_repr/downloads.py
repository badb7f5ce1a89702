"""Verified downloads: streamed to a temporary file, checked, then renamed into place."""

from __future__ import annotations

import hashlib
import os
import tempfile
import urllib.error
import urllib.request
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tqdm.auto import tqdm

from .errors import ChecksumError
from .io import digest_matches

if TYPE_CHECKING:
    from .cfg import Source


def download_url(url: str, dst: Path, source: Source | None = None, timeout: float = 60) -> str:
    """Stream ``url`` to ``dst`` with a progress bar, verifying before the final rename.

    Returns the file's sha256. A failed checksum deletes the partial file and raises
    ``ChecksumError``; nothing is left under ``dst``.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".part", dir=dst.parent)
    tmp = Path(tmp_name)
    os.fchmod(fd, 0o644)
    algo = source.checksum[0] if source is not None and source.checksum else "sha256"
    hashers: dict[str, Any] = {"sha256": hashlib.sha256()}
    hashers.setdefault(algo, hashlib.new(algo))
    try:
        try:
            req = urllib.request.Request(url, headers={"User-Agent": "hindex"})
            with os.fdopen(fd, "wb") as f, urllib.request.urlopen(req, timeout=timeout) as resp:
                total = int(resp.headers.get("Content-Length") or 0) or None
                with tqdm(total=total, unit="B", unit_scale=True, desc=dst.name, leave=False) as bar:
                    for chunk in iter(lambda: resp.read(1 << 20), b""):
                        f.write(chunk)
                        for h in hashers.values():
                            h.update(chunk)
                        bar.update(len(chunk))
                f.flush()
                os.fsync(f.fileno())
        except (urllib.error.URLError, OSError) as exc:  # no network, DNS, HTTP status, timeout
            from .errors import DownloadError

            why = getattr(exc, "reason", None) or getattr(exc, "strerror", None) or exc
            raise DownloadError(f"cannot download {url} ({why}); check the network, or fetch it elsewhere") from None
        if source is not None and source.checksum is not None:
            expected = source.checksum[1]
            actual = hashers[algo].hexdigest()
            if not digest_matches(actual, expected):
                raise ChecksumError(
                    f"download of {url} failed its {algo} check: expected {expected}, got "
                    f"{actual}; the partial file was deleted, nothing was cached"
                )
        os.replace(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)
    return hashers["sha256"].hexdigest()


_REACHABLE: dict[tuple[str, int], bool] = {}


def host_reachable(url: str, timeout: float = 3.0) -> bool:
    """Whether a TCP connection to ``url``'s host and port opens within ``timeout`` s (cached
    per process). Downloads ask first, so a machine without network fails in seconds instead
    of after a client's retries."""
    from urllib.parse import urlparse

    u = urlparse(url)
    if not u.hostname:
        return False
    key = (u.hostname, u.port or (443 if u.scheme == "https" else 80))
    if key not in _REACHABLE:
        import socket

        try:
            socket.create_connection(key, timeout=timeout).close()
            _REACHABLE[key] = True
        except OSError:
            _REACHABLE[key] = False
    return _REACHABLE[key]


def url_host(url: str) -> str | None:
    """The host name of a URL."""
    from urllib.parse import urlparse

    return urlparse(url).hostname


DownloadError = (urllib.error.URLError, OSError, TimeoutError)
"""What a failed download raises (besides ``ChecksumError``): catch these to fall back."""
