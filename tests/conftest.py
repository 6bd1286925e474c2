import os

import pytest

# Warp keeps its kernels in the usual cache, also when a test run sets no environment (importing warp_envs keeps it quiet).
os.environ.setdefault("WARP_CACHE_PATH", os.path.expanduser("~/.cache/warp"))


@pytest.fixture(autouse=True)
def _torch_threads():
    import torch

    # the networks of the tests are small: one thread is fastest, and runs do not depend on the core count
    torch.set_num_threads(1)
    yield
