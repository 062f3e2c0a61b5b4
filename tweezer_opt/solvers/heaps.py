"""Binary min-heaps on two parallel numpy arrays (keys, items), for numba kernels.

Keys may be of any numeric dtype. The heap holds ``n`` entries in
``keys[:n]`` / ``items[:n]``; both functions return the new size. Lazy deletion
is the caller's: a Dijkstra pushes a trap again when its distance drops and
skips stale entries when it pops them. Equal keys pop in no particular order
(the same order every run).
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a declared dependency
    njit = None  # type: ignore[assignment]

__all__ = ["heap_pop", "heap_push"]


def _heap_push_py(
    keys: np.ndarray, items: np.ndarray, n: int, key: Any, item: int
) -> int:  # pragma: no cover - compiled by numba
    """Add ``(key, item)`` to the heap of size ``n`` (the arrays must have room)."""
    j = n
    while j > 0:
        p = (j - 1) // 2
        if keys[p] <= key:
            break
        keys[j] = keys[p]
        items[j] = items[p]
        j = p
    keys[j] = key
    items[j] = item
    return n + 1


def _heap_pop_py(
    keys: np.ndarray, items: np.ndarray, n: int
) -> tuple[Any, int, int]:  # pragma: no cover - compiled by numba
    """Remove the smallest entry of the heap of size ``n`` (> 0): ``(key, item, n - 1)``."""
    key = keys[0]
    item = items[0]
    n -= 1
    last_key = keys[n]
    last_item = items[n]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and keys[c + 1] < keys[c]:
            c += 1
        if keys[c] >= last_key:
            break
        keys[i] = keys[c]
        items[i] = items[c]
        i = c
    keys[i] = last_key
    items[i] = last_item
    return key, item, n


if njit is not None:
    heap_push = njit(cache=True, nogil=True)(_heap_push_py)
    heap_pop = njit(cache=True, nogil=True)(_heap_pop_py)
else:  # pragma: no cover - numba is a declared dependency
    heap_push, heap_pop = _heap_push_py, _heap_pop_py
