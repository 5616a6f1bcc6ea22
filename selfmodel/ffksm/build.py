"""Build an FFKSMModule from the config (or from a checkpoint) and the datamodule's camera."""

from __future__ import annotations

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from selfmodel.builders import instantiate_optional
from selfmodel.checkpoints import checkpoint_config
from selfmodel.ffksm.module import FFKSMModule, MaskPipeline
from sim.camera_file import camera_to_mapping


def build_pipeline(cfg: DictConfig) -> MaskPipeline:
    denoiser = instantiate_optional(cfg.get("denoise"))
    segmenter = instantiate_optional(cfg.get("segment"))
    return MaskPipeline(denoiser=denoiser, segmenter=segmenter)


def build_ffksm(cfg: DictConfig, datamodule, trained: dict | None = None) -> FFKSMModule:
    """The self-model for ``datamodule``'s camera, with the pipeline of ``cfg``.

    With ``trained`` (a checkpoint loaded by the runner) the network layout comes from the checkpoint's own
    config and its field weights are restored; the camera and the pipeline are the current run's.
    """
    model_cfg = cfg.model if trained is None else OmegaConf.create(checkpoint_config(trained)["model"])
    module_cfg = OmegaConf.to_container(model_cfg.module, resolve=True)
    field = module_cfg.setdefault("field", {})
    if field.get("n_joints") is None:  # the self-model's input size follows the data's joint count
        field["n_joints"] = int(getattr(datamodule, "n_joints", 4))
    renderer = module_cfg.setdefault("renderer", {})
    if renderer.get("workspace_radius") is None:
        renderer["workspace_radius"] = float(datamodule.workspace_radius)
    camera = camera_to_mapping(datamodule.camera)
    module = instantiate(module_cfg, camera=camera, pipeline=build_pipeline(cfg), _convert_="all")
    if trained is not None:
        state = trained["state_dict"]
        module.field.load_state_dict({k[len("field.") :]: v for k, v in state.items() if k.startswith("field.")})
        # A denoiser tuned end to end with the self-model travels with it, if this run uses the same one.
        saved = checkpoint_config(trained)
        same_denoiser = saved.get("denoise") == OmegaConf.to_container(cfg.get("denoise"), resolve=True)
        if model_cfg.module.get("train_pipeline") and same_denoiser:
            prefix = "pipeline.denoiser."
            denoiser_state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
            module.pipeline.denoiser.load_state_dict(denoiser_state)
    return module
