"""The distribution's name and installed version (torch-free: run records and file metadata
read it without importing the encoder stack)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

DISTRIBUTION = "hindex-dex"
"""The name on the package index (``pip install hindex-dex``); ``hindex`` there is another project."""

try:
    __version__ = version(DISTRIBUTION)
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
