"""set_threads: torch's and numpy's BLAS thread counts, and bad counts refused."""

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info

from cass.errors import InputError
from cass.threads import set_threads


def test_set_threads_sets_torch_and_blas():
    before = torch.get_num_threads()
    try:
        set_threads(1)
        assert torch.get_num_threads() == 1
        blas = [p for p in threadpool_info() if p["user_api"] == "blas"]
        assert blas and all(p["num_threads"] == 1 for p in blas)
        a = np.random.default_rng(0).normal(size=(64, 64))
        np.testing.assert_allclose(a @ np.eye(64), a)  # BLAS still works
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("bad", [0, -2, 1.5, True])
def test_set_threads_refuses_bad_counts(bad):
    with pytest.raises(InputError, match="threads"):
        set_threads(bad)
