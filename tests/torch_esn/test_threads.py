import pytest
import torch

from torch_esn import ESN, Reservoir, threads


def test_threads_sets_and_restores_the_count():
    before = torch.get_num_threads()
    with threads.threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with threads.threads(None):  # unchanged
        assert torch.get_num_threads() == before
    with pytest.raises(RuntimeError), threads.threads(1):
        raise RuntimeError("restored on errors too")
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="count must be a positive integer"):
        with threads.threads(0):
            pass


def test_closed_loops_run_single_threaded_and_give_the_same_numbers():
    seen = []

    class Watching(Reservoir):
        def step(self, *args, **kwargs):
            seen.append(torch.get_num_threads())
            return super().step(*args, **kwargs)

    res = Watching(1, 30, seed=0, dtype=torch.float64)
    esn = ESN(res, 1)
    u0, h0 = torch.full((2, 1), 0.1, dtype=torch.float64), torch.zeros(2, 30, dtype=torch.float64)
    one, _ = esn.generate(20, u0, h0)
    assert set(seen) == {1}
    with threads.threads(2):  # torch's own count, two whatever the test runner's default
        many, _ = esn.generate(20, u0, h0, threads=None)
    torch.testing.assert_close(one, many, rtol=0, atol=1e-14)
