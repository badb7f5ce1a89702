"""Keep freed memory for reuse: glibc's allocator settings for the training processes.

An RL iteration allocates the same large buffers again and again (the update's activations over
20,000 samples, the sampled trajectories). glibc serves each block above a threshold with a fresh
``mmap`` and hands it back on free, so every iteration page-faults and zeroes those pages anew:
door's state DAPG spent about half its update time in the kernel (50 % system time, measured with
``top``), and the update ran 1.6x slower than the same update repeated in a warm process. A fixed
mmap threshold (glibc's maximum, 32 MiB) and a trim threshold no iteration reaches keep freed
blocks in the heap instead. Values only move in memory; results are unchanged.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys

_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
MMAP_THRESHOLD = 32 * 1024 * 1024
TRIM_THRESHOLD = 2**31 - 1
TOP_PAD = 256 * 1024 * 1024


@functools.cache
def _glibc() -> ctypes.CDLL | None:
    """The C library, loaded once (``find_library`` runs ``ldconfig``); None off Linux or where it
    cannot be loaded."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None


@functools.cache
def keep_freed_memory() -> bool:
    """Apply the settings above to this process (once); False where the C library is not glibc."""
    libc = _glibc()
    mallopt = getattr(libc, "mallopt", None)
    if mallopt is None:
        return False  # not Linux, or musl and others: no mallopt
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    ok &= mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    ok &= mallopt(_M_TOP_PAD, TOP_PAD) == 1
    return bool(ok)


def release_freed_memory() -> bool:
    """Hand the heap's freed blocks back to the OS (glibc's ``malloc_trim(0)``): what a run does when
    it ends, so that the next trial of a sequential sweep (the same process) does not start holding
    the memory ``keep_freed_memory`` kept for this one (door's second rrl trial once peaked at 1.75 GB
    against the 1.2 GB it needed on its own). False where the C library is not glibc."""
    trim = getattr(_glibc(), "malloc_trim", None)
    if trim is None:
        return False
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    trim(0)
    return True
