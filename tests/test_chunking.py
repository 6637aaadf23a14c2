"""sdp_client.chunking: the soft mask and the re-indexing of the previous chunk for real-time chunking."""

import numpy as np
import pytest

from sdp_client.chunking import aligned_plan, soft_mask


def test_soft_mask_is_one_then_decays_then_zero():
    w = soft_mask(12, 2, 7)
    assert w.dtype == np.float64 and w.shape == (12,)
    np.testing.assert_array_equal(w[:2], 1.0)
    np.testing.assert_array_equal(w[7:], 0.0)
    assert np.all(np.diff(w[2:7]) < 0) and np.all((w[2:7] > 0) & (w[2:7] < 1))
    with pytest.raises(ValueError, match="frozen <= overlap <= horizon"):
        soft_mask(4, 1, 5)


def test_aligned_plan_reindexes_the_previous_chunk_to_the_new_steps():
    h, to = 12, 2
    chunk = np.arange(h, dtype=np.float64).reshape(1, h, 1, 1) * np.ones((1, h, 1, 13))  # index i holds i
    plan, w = aligned_plan(chunk, chunk_step=0, step=8, n_obs_steps=to, committed=0)
    # new index i is step 8 - 1 + i, which the old chunk (step 0) holds at index i + 8; it covers 4 indices
    np.testing.assert_array_equal(plan[0, :4, 0, 0], [8, 9, 10, 11])
    np.testing.assert_array_equal(plan[0, 4:, 0, 0], 11)  # not covered: the last action, weight 0
    np.testing.assert_array_equal(w, soft_mask(h, 1, 4))  # the past step frozen, the rest of the old horizon decays
    plan, w = aligned_plan(chunk, chunk_step=0, step=5, n_obs_steps=to, committed=3)  # 3 actions still queued
    np.testing.assert_array_equal(plan[0, :7, 0, 0], np.arange(5, 12))
    np.testing.assert_array_equal(w, soft_mask(h, 4, 7))
    _, w = aligned_plan(chunk, chunk_step=0, step=20, n_obs_steps=to, committed=0)
    np.testing.assert_array_equal(w, 0.0)  # the old chunk has run out: nothing to agree with
    with pytest.raises(ValueError, match="after the request's step"):
        aligned_plan(chunk, chunk_step=9, step=8, n_obs_steps=to, committed=0)
