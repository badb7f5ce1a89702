"""Exception types raised by hindex_repr.

Each one subclasses the built-in exception a caller would naturally catch
(``ValueError``, ``FileNotFoundError``), so generic handlers keep working, while
tests and tools can tell the failure modes apart.
"""

from __future__ import annotations


class HindexError(Exception):
    """Base of every error hindex raises on purpose (catch this to handle them all)."""


class UnknownEncoderError(HindexError, ValueError):
    """An encoder name that is not in the registry."""


class WeightsNotFoundError(HindexError, FileNotFoundError):
    """No usable checkpoint: not cached, not downloadable (offline), or not supplied."""


class ChecksumError(HindexError, ValueError):
    """A checkpoint's digest differs from the one its upstream published."""


class CheckpointLayoutError(HindexError, ValueError):
    """A checkpoint's keys do not match the layout its encoder family expects."""


class UnsafeCheckpointError(HindexError, ValueError):
    """A checkpoint whose unpickling would need code beyond plain tensors and containers."""


class AdapterMismatchError(HindexError, ValueError):
    """An adapter file made for a different base encoder or architecture."""


class DataError(HindexError, ValueError):
    """An input file that cannot be used: truncated, the wrong kind, missing keys, wrong shapes."""


class DownloadError(HindexError, OSError):
    """A download that could not be made (no network, host unreachable, HTTP error)."""


class ConfigError(HindexError, ValueError):
    """A configuration value outside what is accepted (each message names value and fix)."""


class RunDirError(HindexError, RuntimeError):
    """A run folder that cannot be used as asked (another run's, incomplete, or not a run)."""


class RenderBackendError(HindexError, RuntimeError):
    """No OpenGL context could be made for rendering (names the system package to install)."""


class SimulationDriftError(HindexError, RuntimeError):
    """The simulator or renderer differs from the reference setup and the run was asked to refuse
    (``--strict-sim``); the message names what moved."""
