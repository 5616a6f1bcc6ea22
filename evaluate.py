"""Score a trained checkpoint, or a training-free model such as a denoiser, on the test split.

python evaluate.py ckpt_path=outputs/ffksm/.../checkpoints/last.ckpt
python evaluate.py model=denoise noise=sp noise.p=0.1 denoise=median
"""

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from selfmodel.run.cli import run_entry, start_entry_point
from selfmodel.run.evaluate import evaluate


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> float | None:
    in_sweep = HydraConfig.get().mode == RunMode.MULTIRUN
    return run_entry(evaluate, cfg, in_sweep=in_sweep)


if __name__ == "__main__":
    start_entry_point("config")  # a bad override: one line and exit 2, before Hydra's own report
    main()
