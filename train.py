"""Train a model of the study (default: the FFKSM self-model on the simulated arm) and score it.

python train.py                          # FFKSM on the simulated arm, white background, clean images
python train.py noise=sp noise.p=0.1     # ... under salt-and-pepper noise
python train.py -m noise=blur,sp,gauss   # a sweep
"""

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from selfmodel.run.cli import run_entry, start_entry_point
from selfmodel.run.train import train


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> float | None:
    in_sweep = HydraConfig.get().mode == RunMode.MULTIRUN
    return run_entry(train, cfg, in_sweep=in_sweep)


if __name__ == "__main__":
    start_entry_point("config")  # a bad override: one line and exit 2, before Hydra's own report
    main()
