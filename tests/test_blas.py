"""The BLAS thread count (:mod:`dsn_core.blas`): set at run time, a product reproduces the
bits of a process started with that count, which is what ``replay verify`` relies on to
recompute a large network's bag."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from dsn_core import blas
from dsn_core.errors import DsnCoreError

#: The size of the product: from here on OpenBLAS splits it over its threads (the error
#: system of a 100-sensor ring has 404 rows).
DIM = 404
_CHILD = f"""
import sys
import numpy as np
r = np.random.default_rng(0)
A, B = r.standard_normal(({DIM}, {DIM})), r.standard_normal(({DIM}, {DIM}))
sys.stdout.buffer.write((A @ B).tobytes())
"""


def _product_of_a_process_with(threads: int) -> bytes:
    env = {**os.environ, 'OPENBLAS_NUM_THREADS': str(threads)}
    return subprocess.run([sys.executable, '-c', _CHILD], env=env, check=True,
                          capture_output=True, timeout=60).stdout


def test_a_product_under_using_n_has_the_bits_of_a_process_started_with_n_threads():
    r = np.random.default_rng(0)
    A, B = r.standard_normal((DIM, DIM)), r.standard_normal((DIM, DIM))
    one, two = _product_of_a_process_with(1), _product_of_a_process_with(2)
    assert one != two, 'the thread count no longer changes this product: pick a larger DIM'
    with blas.using(1):
        assert (A @ B).tobytes() == one
    with blas.using(2):
        assert (A @ B).tobytes() == two


def test_using_sets_the_count_and_restores_it_and_the_environment(monkeypatch):
    monkeypatch.delenv('OPENBLAS_NUM_THREADS', raising=False)
    own = blas.threads()
    assert isinstance(own, int) and own >= 1    # the numpy wheel's OpenBLAS
    with blas.using(3):
        assert blas.threads() == 3
        assert os.environ['OPENBLAS_NUM_THREADS'] == '3'   # for an OpenBLAS loaded later
    assert blas.threads() == own
    assert 'OPENBLAS_NUM_THREADS' not in os.environ


@pytest.mark.parametrize('bad', [0, -1, True, 1.5, '2'])
def test_a_bad_thread_count_is_one_clear_error(bad):
    with pytest.raises(DsnCoreError, match=r'BLAS threads must be an integer >= 1, got'):
        blas.set_threads(bad)
