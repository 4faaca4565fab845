"""``nasfm._arrays.batch_vector``: one writable, contiguous layout whatever the batch."""

from __future__ import annotations

import numpy as np

from nasfm._arrays import batch_vector


def test_a_scalar_becomes_a_writable_vector_even_for_one_environment():
    for B in (1, 4):
        v = batch_vector(7, np.uint64, B)
        assert v.dtype == np.uint64 and v.shape == (B,) and v.flags.writeable
        assert v.flags.c_contiguous and (v == 7).all()


def test_a_vector_already_laid_out_is_passed_on_and_a_read_only_one_is_copied():
    a = np.arange(3, dtype=np.int64)
    assert batch_vector(a, np.int64, 3) is a
    view = np.broadcast_to(np.int64(2), (3,))
    got = batch_vector(view, np.int64, 3)
    assert got is not view and got.flags.writeable and (got == 2).all()
