"""Empty-space skipping in training (model.module.occupancy): the flat per-point field, the grid kept up to date,
and training steps that skip empty samples but never a sample of a robot ray."""

import pytest
import torch

from selfmodel.ffksm.field import FFKSMField
from selfmodel.ffksm.occupancy import Occupancy, OccupancyGrid
from selfmodel.ffksm.samplers import sample_pixels
from tests.helpers import small_ffksm


@pytest.mark.parametrize("injection", ["trunk", "every_layer", "gated"])
@pytest.mark.parametrize("frame", [True, False])
def test_flat_per_point_field_is_the_batched_field(injection, frame):
    torch.manual_seed(0)
    field = FFKSMField(width=16, num_frequencies=3, n_joints=4, kinematic_injection=injection,
                       virtual_frame_prior=frame)
    for p in field.parameters():  # the per-pose layers start at zero: give every term a value
        torch.nn.init.normal_(p, std=0.3)
    points, q = torch.randn(3, 7, 3) * 0.2, torch.randn(3, 4)
    sigma, vis = field(points, q)
    pose = torch.arange(3).repeat_interleave(7)
    flat_sigma, flat_vis = field.forward_points(field.query_points(points, q).reshape(-1, 3), pose, q)
    assert torch.allclose(sigma.flatten(), flat_sigma, atol=1e-5)
    assert torch.allclose(vis.flatten(), flat_vis, atol=1e-5)
    # Any subset in any order, each point with its own pose.
    keep = torch.tensor([20, 3, 9, 0, 14])
    sub_sigma, _ = field.forward_points(field.query_points(points, q).reshape(-1, 3)[keep], pose[keep], q)
    assert torch.allclose(sub_sigma, sigma.flatten()[keep], atol=1e-5)


def test_an_empty_grid_skips_every_sample_except_on_robot_rays(tiny_datamodule):
    dm = tiny_datamodule
    m = small_ffksm(dm)
    q = torch.from_numpy(dm.renders["train"].q[:4])
    masks = torch.from_numpy(dm.renders["train"].robot_mask[:4])[:, None].float()
    idx, _ = sample_pixels(masks, 64, 0.5, 2, generator=torch.Generator().manual_seed(0))
    robot = torch.gather(masks.flatten(1), 1, idx) > 0.5
    assert robot.any() and (~robot).any()
    empty = OccupancyGrid(torch.zeros(16, 16, 16, dtype=torch.bool), m.sampler.radius)
    full = m.render_rays(q, idx, jitter=False)
    kept = m.render_rays(q, idx, jitter=False, occupancy=empty, keep_rays=robot)
    assert torch.allclose(kept[robot], full[robot], atol=1e-6)  # every sample of a robot ray is evaluated
    assert torch.equal(kept[~robot], torch.zeros_like(kept[~robot]))  # nothing else is
    # A skipped sample has no gradient; a kept one has.
    kept.sum().backward()
    assert all(p.grad is not None for p in m.field.parameters())


def test_training_remakes_the_grid_every_few_steps_at_recent_poses(tiny_datamodule):
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=2, occupancy=dict(enabled=True, every=3, poses=6, resolution=8))
    assert m.occupancy.start == 2  # null start: the end of the warm-up
    m.log = lambda *args, **kwargs: None  # no trainer here
    made, real = [], m.occupancy_grid

    def grid_at(q_ref, *args):
        made.append((n, len(q_ref)))
        return real(q_ref, *args)

    m.occupancy_grid = grid_at
    batch = next(iter(dm.train_dataloader()))
    q = batch["q"][:2]
    for n in range(9):
        grid = m._training_grid(q + 0.01 * n, n)
        assert (grid is None) == (n < 2)
    assert made == [(2, 6), (5, 6), (8, 6)]
    assert m._recent_q.shape == (6, q.shape[1])
    assert torch.allclose(m._recent_q[:2], q + 0.08)  # the newest poses first


def test_a_training_step_with_skipping_trains_and_evaluates_fewer_points(tiny_datamodule):
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=0, occupancy=dict(enabled=True, every=1, poses=8, resolution=8, threshold=0.9))
    m.log = lambda *args, **kwargs: None
    counted = {"n": 0}
    forward_points = m.field.forward_points

    def counting(frame_points, pose, q):
        counted["n"] += frame_points.shape[0]
        return forward_points(frame_points, pose, q)

    m.field.forward_points = counting
    batch = next(iter(dm.train_dataloader()))
    loss = m.training_step(batch, 0)
    assert torch.isfinite(loss) and loss > 0
    loss.backward()
    assert m.field.head[-1].weight.grad.abs().sum() > 0
    # A fresh field's share is ~0.02 everywhere, under this threshold: only robot rays' samples are kept.
    assert 0 < counted["n"] < len(batch["q"]) * m.hparams.rays_per_image * m.sampler.num_samples / 2


@pytest.mark.parametrize("values,message", [
    (dict(every=0), r"^model.module.occupancy.every must be an integer >= 1, got 0$"),
    (dict(enabled="yes"), r"^model.module.occupancy.enabled must be true or false"),
    (dict(threshold=1.0), r"^model.module.occupancy.threshold must be in \[0, 1\)"),
    (dict(resolution=1), r"^model.module.occupancy.resolution must be an integer >= 2"),
])
def test_bad_training_occupancy_settings_raise_one_line(values, message):
    with pytest.raises(ValueError, match=message):
        Occupancy(**values)


def test_an_empty_grid_without_robot_rays_still_trains(tiny_datamodule):
    """A field dense nowhere gives an empty grid; skipping every sample would leave the loss without a gradient
    (and the field unable to grow): then the step evaluates every sample."""
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=0, occupancy=dict(enabled=True, start=0, every=1, poses=8, resolution=8,
                                                       threshold=0.9, keep_robot_rays=False))
    m.log = lambda *args, **kwargs: None
    batch = next(iter(dm.train_dataloader()))
    loss = m.training_step(batch, 0)
    assert loss.requires_grad
    loss.backward()
    assert m.field.head[-1].weight.grad.abs().sum() > 0
