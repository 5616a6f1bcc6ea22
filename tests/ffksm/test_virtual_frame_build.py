"""An ``auto`` virtual frame decided from the robot's kinematics at build time: on the project's arm the
self-model is FFKSM's network with the same initial weights as ``virtual_frame_prior=true``; data without
kinematics stays ``auto``; a checkpoint saved in the auto layout keeps it."""

from types import SimpleNamespace

import torch

from selfmodel.ffksm.build import resolve_virtual_frame
from selfmodel.ffksm.field import FFKSMField
from sim.robot import VirtualFrameCheck

FITS = VirtualFrameCheck(True, ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)), "yaw and pitch meet at the origin")
PITCH_FIRST = VirtualFrameCheck(False, None, "joint 'a' is not a yaw")


def _field_config(**kw):
    return {"virtual_frame_prior": "auto", "n_joints": 4, "num_frequencies": 3, "joint_frequencies": 2,
            "width": 16, **kw}


def _robot(check):
    return SimpleNamespace(virtual_frame=lambda: check)


def test_a_robot_that_fits_gets_ffksms_field_with_its_initial_weights():
    cfg = _field_config()
    resolve_virtual_frame(cfg, _robot(FITS))
    assert cfg["virtual_frame_prior"] is True and cfg["virtual_frame_joints"] == [0, 1]
    torch.manual_seed(0)
    decided = FFKSMField(**cfg)
    torch.manual_seed(0)
    fixed = FFKSMField(**_field_config(virtual_frame_prior=True))
    assert decided.kin_encoder[0].in_features == fixed.kin_encoder[0].in_features
    a, b = decided.state_dict(), fixed.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_pitch_first_robot_runs_free_form_and_data_without_kinematics_stays_auto():
    cfg = _field_config()
    resolve_virtual_frame(cfg, _robot(PITCH_FIRST))
    assert cfg["virtual_frame_prior"] is False
    no_kinematics = _field_config()
    resolve_virtual_frame(no_kinematics, _robot(None))
    assert no_kinematics["virtual_frame_prior"] == "auto"
    fixed = _field_config(virtual_frame_prior=True)
    resolve_virtual_frame(fixed, _robot(PITCH_FIRST))  # a fixed choice is the user's: never changed
    assert fixed["virtual_frame_prior"] is True


def test_a_checkpoint_in_the_auto_layout_keeps_it():
    saved = FFKSMField(**_field_config())  # auto: the kinematic encoder takes all 4 joints
    state = {f"field.{k}": v for k, v in saved.state_dict().items()}
    cfg = _field_config()
    resolve_virtual_frame(cfg, _robot(FITS), state)
    assert cfg["virtual_frame_prior"] == "auto"
    FFKSMField(**cfg).load_state_dict(saved.state_dict())
    decided = FFKSMField(**_field_config(virtual_frame_prior=True))
    state = {f"field.{k}": v for k, v in decided.state_dict().items()}
    cfg = _field_config()
    resolve_virtual_frame(cfg, _robot(FITS), state)
    assert cfg["virtual_frame_prior"] is True
