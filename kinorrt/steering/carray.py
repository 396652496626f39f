"""The data address of a numpy array, for the ctypes calls of the hot paths.

``a.ctypes.data`` builds a `numpy.ctypeslib` object through two Python-level frames (about
1.5 us); `address` asks the buffer protocol instead (``ctypes.c_char.from_buffer``, C only,
about a quarter of that). The planners make several such calls per iteration. Read-only,
empty or non-contiguous arrays, which the buffer route refuses, take ``a.ctypes.data``."""
from __future__ import annotations

import ctypes

_FROM_BUFFER = ctypes.c_char.from_buffer
_ADDRESSOF = ctypes.addressof


def address(a) -> int:
    """The address of the first element of the numpy array ``a`` (C-contiguous for C code
    that walks it)."""
    try:
        return _ADDRESSOF(_FROM_BUFFER(a))
    except (TypeError, ValueError, BufferError):
        return a.ctypes.data
