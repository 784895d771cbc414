"""The process's own memory: what the kernel counts, and glibc's allocator settings.

tracemalloc sees only Python's and numpy's allocations; numba's runtime, LLVM and the C
libraries allocate beside it. :func:`process_memory` reads the kernel's figures instead.
:func:`pin_malloc_thresholds` keeps glibc from holding freed large arrays in its heap;
:func:`release_code_pages` hands LLVM's machine code back to the page cache once numba has
loaded the kernels.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import numpy as np

__all__ = ["gather_rows", "pin_malloc_thresholds", "process_memory", "release_code_pages"]

# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD = 128 << 10  # glibc's own starting value (bytes)
_MADV_DONTNEED = 4

_pinned = False


def process_memory() -> dict[str, float]:
    """Resident memory of this process, MiB: ``rss``, ``peak`` (VmHWM), ``anon``, ``file``.

    ``anon`` is memory only this process can give back (heap, numpy arrays, the map tiles);
    ``file`` the pages of mapped files (shared libraries: LLVM's, numpy's) that the kernel can
    reclaim and re-read. Empty where ``/proc/self/status`` does not exist (not Linux).
    """
    keys = {"VmRSS": "rss", "VmHWM": "peak", "RssAnon": "anon", "RssFile": "file"}
    values: dict[str, float] = {}
    try:
        with open("/proc/self/status", encoding="ascii") as stream:
            for line in stream:
                key, _, rest = line.partition(":")
                if key in keys:
                    values[keys[key]] = int(rest.split()[0]) / 1024  # kB -> MiB
    except OSError:
        return {}
    return values


def pin_malloc_thresholds() -> bool:
    """Fix glibc's mmap and trim thresholds at 128 KiB; True when done (glibc only).

    Notes
    -----
    glibc serves an allocation of at least the mmap threshold with its own ``mmap`` and
    returns it to the kernel when freed. By default the threshold rises to the size of each
    such block freed (up to 32 MiB), so after the engine frees its first tile table (MiBs),
    later tables and scratch arrays of that size come from the heap instead, and freed heap
    memory is rarely given back: the freed tables stay resident. Setting the thresholds
    explicitly turns that adjustment off (``mallopt(3)``, "M_MMAP_THRESHOLD"); on the
    freiburg-campus replay it lowers the peak RSS by about 7 MB (docs/benchmarks.md, issue 17).
    It changes where memory comes from, never what a computation gives.
    """
    global _pinned
    if _pinned:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl has no mallopt
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    done = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD) == 1
    done = mallopt(_M_TRIM_THRESHOLD, _MMAP_THRESHOLD) == 1 and done
    _pinned = done
    return done


def gather_rows(array: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """``array[parents]`` for a C-contiguous array with one row per parent, written in place.

    Resampling replaces row ``i`` with row ``parents[i]``; ``array[parents]`` would build a
    second array of the same size while the first is alive (the tile tables and stamps of every
    particle: 13 MiB on the freiburg-campus log). Here each row is overwritten only once no row
    still to be written reads it; rows on a cycle (``parents = [1, 0]``) are read from a copy of
    just those rows. Returns ``array`` (or a new array when the shapes do not allow it).
    """
    parents = np.asarray(parents, dtype=np.int64)
    n = array.shape[0]
    if parents.shape != (n,) or not array.flags.c_contiguous:
        return np.ascontiguousarray(array[parents])
    todo = parents != np.arange(n)
    readers = np.bincount(parents[todo], minlength=n)  # rows still to be written that read it
    ready = [int(i) for i in np.flatnonzero(todo & (readers == 0))]
    while ready:
        row = ready.pop()
        source = int(parents[row])
        array[row] = array[source]
        todo[row] = False
        readers[source] -= 1
        if todo[source] and readers[source] == 0:
            ready.append(source)
    left = np.flatnonzero(todo)
    if left.size:  # cycles: their sources are all unwritten, so copy those rows first
        sources = np.unique(parents[left])
        saved = array[sources].copy()
        array[left] = saved[np.searchsorted(sources, parents[left])]
    return array


def release_code_pages(library: str = "libllvmlite") -> float:
    """Drop this process's resident pages of ``library``'s machine code; MiB released.

    Notes
    -----
    numba runs LLVM (``libllvmlite.so``, 170 MB of code) to start its runtime and to load or
    compile kernels; the kernels then run without it. The code pages it touched stay resident:
    51 MiB after the runtime starts, a quarter of the RSS before any map. ``madvise(2)``
    ``MADV_DONTNEED`` on the library's executable mappings unmaps those pages from this
    process; they are clean copies of the file, so the next call into LLVM (a kernel loaded or
    compiled later) faults them back in from the page cache, slower by a page fault each but
    otherwise the same. Only ``r-xp`` (never written) mappings are touched: dropping a written
    private page would revert it to the file's content. Linux only; elsewhere it returns 0.
    """
    if not sys.platform.startswith("linux"):
        return 0.0
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as stream:
            spans = [line.split() for line in stream]
    except OSError:
        return 0.0
    madvise = libc.madvise
    madvise.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int)
    madvise.restype = ctypes.c_int
    before = process_memory().get("file", 0.0)
    for fields in spans:
        if len(fields) < 6 or fields[1] != "r-xp" or library not in fields[5]:
            continue
        start, end = (int(value, 16) for value in fields[0].split("-"))
        madvise(start, end - start, _MADV_DONTNEED)
    return max(before - process_memory().get("file", before), 0.0)
