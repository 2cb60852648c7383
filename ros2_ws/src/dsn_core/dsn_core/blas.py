"""The BLAS thread count of this process, read and set at run time.

numpy's and scipy's wheels each bundle an OpenBLAS. From about 200 rows on (the error system
of a 50-sensor ring) OpenBLAS splits a matrix product over its threads, and the split decides
how the sums are rounded: the same product with one thread and with two differs in its last
bits. A bag is therefore reproduced bit for bit only with the BLAS thread count of its run.
The recorder writes its count into the bag (:mod:`dsn_bag.layout` ``META_BLAS_THREADS``;
``scripts/launch.sh`` gives every node the same environment) and ``dsn-nav replay verify``
recomputes with that count (:func:`using`).

The count is read and set through OpenBLAS's own functions (``*_get_num_threads``,
``*_set_num_threads``) in the libraries this process has loaded; :func:`threads` is ``None``
where there is none (another BLAS).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
import ctypes
from functools import cache
import os
from typing import Any

import numpy as np  # noqa: F401  (loads numpy's OpenBLAS before the libraries are looked up)

from dsn_core.errors import DsnCoreError

#: Symbol suffixes of OpenBLAS builds: scipy-openblas (64-bit integers and not), plain.
_PREFIXES = ('scipy_openblas_', 'openblas_')
_SUFFIXES = ('64_', '')


def _loaded_openblas() -> list[str]:
    """Paths of the OpenBLAS libraries mapped into this process (Linux ``/proc/self/maps``)."""
    try:
        with open('/proc/self/maps', encoding='utf-8') as f:
            paths = {line.split(None, 5)[5].strip() for line in f
                     if len(line.split(None, 5)) == 6}
    except OSError:
        return []
    return sorted(p for p in paths if 'openblas' in os.path.basename(p).lower()
                  and '.so' in os.path.basename(p))


def _function(lib: ctypes.CDLL, what: str) -> Any | None:
    for prefix in _PREFIXES:
        for suffix in _SUFFIXES:
            fn = getattr(lib, f'{prefix}{what}{suffix}', None)
            if fn is not None:
                return fn
    return None


@cache
def _libraries(key: tuple[str, ...]) -> tuple[tuple[Any, Any], ...]:
    out = []
    for path in key:
        try:
            lib = ctypes.CDLL(path, mode=ctypes.RTLD_LOCAL)
        except OSError:
            continue
        get, put = _function(lib, 'get_num_threads'), _function(lib, 'set_num_threads')
        if get is not None and put is not None:
            get.restype = ctypes.c_int
            put.argtypes = [ctypes.c_int]
            put.restype = None
            out.append((get, put))
    return tuple(out)


def _handles() -> tuple[tuple[Any, Any], ...]:
    return _libraries(tuple(_loaded_openblas()))


def threads() -> int | None:
    """The thread count of numpy's OpenBLAS (the largest over the loaded OpenBLAS libraries);
    ``None`` if none is loaded or it cannot be asked."""
    counts = [int(get()) for get, _ in _handles()]
    return max(counts) if counts else None


def set_threads(n: int) -> None:
    """Use ``n`` BLAS threads from now on in every loaded OpenBLAS, and in any loaded later
    (through ``OPENBLAS_NUM_THREADS``); :class:`~dsn_core.errors.DsnCoreError` if ``n`` is not
    an integer ``>= 1`` or no OpenBLAS can be set."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise DsnCoreError(f'BLAS threads must be an integer >= 1, got {n!r}')
    handles = _handles()
    if not handles:
        raise DsnCoreError('no OpenBLAS whose thread count can be set is loaded')
    for _, put in handles:
        put(n)
    os.environ['OPENBLAS_NUM_THREADS'] = str(n)


@contextmanager
def using(n: int) -> Iterator[None]:
    """Run the block with ``n`` BLAS threads (:func:`set_threads`), then restore the count
    (and ``OPENBLAS_NUM_THREADS``) as they were."""
    before = threads()
    env = os.environ.get('OPENBLAS_NUM_THREADS')
    set_threads(n)
    try:
        yield
    finally:
        if before is not None:
            for _, put in _handles():
                put(before)
        if env is None:
            os.environ.pop('OPENBLAS_NUM_THREADS', None)
        else:
            os.environ['OPENBLAS_NUM_THREADS'] = env
