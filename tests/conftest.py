import os

os.environ.setdefault("WANDB_MODE", "offline")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(min(2, torch.get_num_threads()))


@pytest.fixture(scope="session")
def tiny_datamodule(tmp_path_factory):
    """A small cached set of simulated renders shared by the tests (32x32 images)."""
    from selfmodel.data.sim import SimDataModule

    dm = SimDataModule(
        resolution=32,
        n_train=48,
        n_val=8,
        n_test=12,
        seed=3,
        cache_dir=str(tmp_path_factory.mktemp("renders")),
        batch_size=8,
        progress=False,
    )
    dm.setup()
    return dm
