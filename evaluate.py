"""Score a trained checkpoint, or a training-free model such as a denoiser, on the test split.

python evaluate.py ckpt_path=outputs/ffksm/.../checkpoints/last.ckpt
python evaluate.py model=denoise noise=sp noise.p=0.1 denoise=median
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")  # single-threaded Mesa: forked workers do not hang

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from hydra.types import RunMode  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from selfmodel.cli import run_entry  # noqa: E402


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> float | None:
    in_sweep = HydraConfig.get().mode == RunMode.MULTIRUN
    return run_entry("evaluate", cfg, in_sweep=in_sweep)


if __name__ == "__main__":
    main()
