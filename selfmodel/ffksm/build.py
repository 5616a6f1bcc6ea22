"""Build an FFKSMModule from the config (or from a checkpoint) and the datamodule's camera."""

from __future__ import annotations

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from selfmodel.encoding import encoded_dim
from selfmodel.ffksm.module import FFKSMModule
from selfmodel.pipeline import build_pipeline
from selfmodel.training.checkpoints import checkpoint_config
from sim.camera_file import camera_to_mapping


def resolve_virtual_frame(field: dict, datamodule, state: dict | None = None) -> None:
    """Decide an ``auto`` virtual frame in ``field`` (the field's config, edited in place) from the robot's
    kinematics when the data has them, so that the field is built in the fixed layout: for a robot whose
    joints 0 and 1 are a yaw and a pitch through the origin that is FFKSM's network exactly, with the same
    initial weights as ``virtual_frame_prior=true`` (the auto layout's kinematic encoder takes every joint,
    so its first layer draws other initial weights and trains to other numbers). Data without kinematics
    (npz, recordings) stays ``auto`` and is decided on its frames before training. A checkpoint saved in the
    auto layout (``state`` with a wider kinematic encoder) keeps it.
    """
    if field.get("virtual_frame_prior", "auto") != "auto" or not hasattr(datamodule, "virtual_frame"):
        return
    kinematics = datamodule.virtual_frame()
    if kinematics is None:
        return
    n_joints = int(field["n_joints"])
    kept = n_joints - 2 if kinematics.ok else n_joints
    if state is not None and "field.kin_encoder.0.weight" in state:
        freqs = field.get("joint_frequencies") or field.get("num_frequencies", 10)
        if state["field.kin_encoder.0.weight"].shape[1] != encoded_dim(max(1, kept), int(freqs)):
            return
    field["virtual_frame_prior"] = bool(kinematics.ok)
    if kinematics.ok:
        field["virtual_frame_axes"] = [list(a) for a in kinematics.axes]
        field["virtual_frame_joints"] = [0, 1]
    if state is None:
        layout = "rotating query points by joints 0 and 1" if kinematics.ok else f"free-form on all {n_joints} joints"
        verdict = "fits" if kinematics.ok else "does not fit"
        print(f"virtual frame {verdict} the robot's kinematics ({kinematics.reason}): {layout}")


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
    resolve_virtual_frame(field, datamodule, None if trained is None else trained["state_dict"])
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
