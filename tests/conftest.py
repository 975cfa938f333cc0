import os

import pytest
import torch

if os.environ.get("PYTEST_XDIST_WORKER"):
    # one thread per worker process: two workers on two cores, no oversubscription (tests
    # that are about thread counts set their own)
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _deterministic():
    torch.manual_seed(0)
    yield


@pytest.fixture(params=["native", "torch"])
def harvest_path(request, monkeypatch):
    """Run a test on both the fused CPU kernel and the pure-torch loop."""
    from torch_esn import _native

    if request.param == "torch":
        monkeypatch.setattr(_native, "available", lambda: False)
    elif not _native.available():
        pytest.skip("no C compiler: the fused kernel is unavailable")
    return request.param
