"""Empty-space skipping: the occupancy grid of a field, and renders that skip its empty cells."""

import csv
from types import SimpleNamespace

import pytest
import torch
from torch import nn

from selfmodel.ffksm.evaluate import predicted_occupancy
from selfmodel.ffksm.field import FFKSMField, rotate_into_virtual_frame, rotate_out_of_virtual_frame
from selfmodel.ffksm.module import FFKSMModule
from selfmodel.ffksm.occupancy import OccupancyGrid, cell_centres, dilate_grid, occupancy_grid, reference_poses
from selfmodel.ffksm.samplers import sample_pixels
from selfmodel.ffksm.static import StaticParts
from selfmodel.metrics.shape import voxel_grid
from selfmodel.run.config_check import ConfigError, check_config
from selfmodel.run.train import train
from selfmodel.training.checkpoints import check_resumable
from tests.helpers import TINY, compose_config, small_ffksm


class BallField(nn.Module):
    """A field with a known answer: dense (raw sigma 5) inside a ball of its virtual frame, empty (-20) outside;
    visibility logit 2 everywhere. Counts the points it is asked about."""

    def __init__(self, centre=(0.1, 0.0, 0.05), radius: float = 0.06) -> None:
        super().__init__()
        self.centre, self.radius = torch.tensor(centre), radius
        self.static = StaticParts()
        self.points = 0

    def query_points(self, points, q):
        return rotate_into_virtual_frame(points, q)

    def to_world(self, points, q):
        pts = points[None].expand(len(q), -1, -1) if points.ndim == 2 else points
        return rotate_out_of_virtual_frame(pts, q)

    def forward(self, points, q):
        self.points += points.shape[0] * points.shape[1]
        inside = (self.query_points(points, q) - self.centre).norm(dim=-1) < self.radius
        sigma = torch.where(inside, torch.full_like(inside, 5.0, dtype=points.dtype), torch.tensor(-20.0))
        return sigma, torch.full_like(sigma, 2.0)

    def forward_points(self, frame_points, pose, q):
        self.points += frame_points.shape[0]
        inside = (frame_points - self.centre).norm(dim=-1) < self.radius
        sigma = torch.where(inside, torch.full_like(inside, 5.0, dtype=frame_points.dtype), torch.tensor(-20.0))
        return sigma, torch.full_like(sigma, 2.0)


def test_grid_lookup_cells_and_dilation_have_known_answers():
    centres = cell_centres(0.4, 4)
    assert centres.shape == (4, 4, 4, 3)
    assert torch.allclose(centres[3, 0, 2], torch.tensor([0.3, -0.3, 0.1]))
    occ = torch.zeros(4, 4, 4, dtype=torch.bool)
    occ[3, 0, 2] = True
    grid = OccupancyGrid(occ, 0.4)
    pts = torch.tensor([[0.31, -0.29, 0.12], [0.19, -0.29, 0.12], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    assert grid(pts).tolist() == [True, False, False, True]  # the last is outside the cube: never skipped
    assert grid(pts[None]).shape == (1, 4)
    assert int(dilate_grid(occ, 1).sum()) == 2 * 2 * 3  # clipped at the faces x = 3 and y = 0
    assert torch.equal(dilate_grid(occ, 0), occ)
    with pytest.raises(ValueError, match="resolution"):
        cell_centres(0.4, 0)
    with pytest.raises(ValueError, match="R, R, R"):
        OccupancyGrid(torch.zeros(2, 3, 3), 0.4)


def test_grid_of_a_ball_field_is_the_ball_in_the_virtual_frame():
    field = BallField()
    q = torch.tensor([[0.7, -0.4, 0.2, 0.1], [-1.2, 0.9, -0.3, 0.5]])
    grid = occupancy_grid(field, q, 0.35, resolution=35, threshold=1e-3, dilation=0)
    centres = cell_centres(0.35, 35)
    inside = (centres - field.centre).norm(dim=-1) < field.radius
    # Cell centres are rotated out of the frame and back: equal up to float rounding at the ball's edge.
    assert (grid.occupied ^ inside).sum() <= 0.02 * inside.sum()
    assert 0 < grid.fraction < 0.01
    with pytest.raises(ValueError, match="reference pose"):
        occupancy_grid(field, q[:0], 0.35)


def test_reference_poses_spread_through_the_scored_poses():
    q = torch.arange(20.0)[:, None]
    assert reference_poses(q, 5)[:, 0].tolist() == [0.0, 5.0, 10.0, 14.0, 19.0]
    assert torch.equal(reference_poses(q, 50), q)
    with pytest.raises(ValueError, match="occupancy.scoring.poses"):
        reference_poses(q, 0)


def test_skipping_empty_space_renders_the_ball_field_exactly_with_far_fewer_points(tiny_datamodule):
    dm = tiny_datamodule
    m = small_ffksm(dm)
    m.field = BallField()
    q = torch.from_numpy(dm.renders["test"].q[:3])
    full = m.render_images(q, coarse_to_fine=False)
    full_points = m.field.points
    assert full.max() > 0.9 and (full > 0.5).sum() > 3  # the ball is seen
    grid = m.occupancy_grid(q, resolution=32, threshold=1e-3, dilation=1)
    m.field.points = 0
    fast = m.render_images(q, coarse_to_fine=False, occupancy=grid)
    assert (full - fast).abs().max() < 1e-6
    assert m.field.points < 0.05 * full_points
    # Coarse to fine with the grid is the coarse-to-fine render.
    assert (m.render_images(q, occupancy=grid) - m.render_images(q)).abs().max() < 1e-6


def test_skipped_render_of_a_trained_field_equals_the_full_render(tiny_datamodule):
    torch.manual_seed(0)
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=0)
    q_train = torch.from_numpy(dm.renders["train"].q[:8])
    gt = torch.from_numpy(dm.renders["train"].robot_mask[:8])[:, None].float()
    opt = torch.optim.Adam(m.field.parameters(), lr=3e-3)
    for _ in range(150):
        idx, _w = sample_pixels(gt, 128, 0.5, 2, generator=m.generator, weighted=False)
        loss = ((m.render_rays(q_train, idx, jitter=True) - torch.gather(gt.flatten(1), 1, idx)) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    m.eval()
    q = torch.from_numpy(dm.renders["test"].q)
    counted = {"n": 0}

    def count(_module, args) -> None:
        counted["n"] += args[0].shape[0] * args[0].shape[1]

    m.field.register_forward_pre_hook(count)
    forward_points = m.field.forward_points

    def counted_points(frame_points, pose, q):
        counted["n"] += frame_points.shape[0]
        return forward_points(frame_points, pose, q)

    m.field.forward_points = counted_points
    full = m.render_images(q, coarse_to_fine=False)
    full_points = counted["n"]
    for threshold, tol in ((1e-6, 1e-4), (1e-3, 1e-2)):
        grid = m.occupancy_grid(q, resolution=32, threshold=threshold, dilation=1)
        counted["n"] = 0
        fast = m.render_images(q, coarse_to_fine=False, occupancy=grid)
        assert (full - fast).abs().max() < tol, threshold
        # The grid is never wrong where the full render calls robot.
        assert torch.equal(fast >= 0.5, full >= 0.5)
        assert 0 < counted["n"] < full_points


@pytest.mark.parametrize("override,message", [
    ("model.module.occupancy.scoring.enabled=2", r"^model.module.occupancy.scoring.enabled must be true or false"),
    ("model.module.occupancy.scoring.resolution=0",
     r"^model.module.occupancy.scoring.resolution must be an integer >= 1"),
    ("model.module.occupancy.scoring.poses=0", r"^model.module.occupancy.scoring.poses must be an integer >= 1"),
    ("model.module.occupancy.scoring.threshold=-1", r"^model.module.occupancy.scoring.threshold must be a number >= 0"),
    ("model.module.occupancy.scoring.dilation=-1", r"^model.module.occupancy.scoring.dilation must be an integer >= 0"),
    ("+model.module.occupancy.scoring.size=3", r"^model.module.occupancy.scoring.size is not a setting"),
])
def test_bad_occupancy_settings_are_refused_in_one_line(tmp_path, override, message):
    cfg = compose_config(tmp_path / "run", tmp_path / "cache", [*TINY, override])
    with pytest.raises(ConfigError, match=message) as info:
        check_config(cfg, "train")  # train.py scores after training
    assert "\n" not in str(info.value)


def test_morphology_with_the_grid_finds_the_same_voxels_with_fewer_points():
    field = BallField()
    module = SimpleNamespace(field=field, renderer=SimpleNamespace(activation="relu"))
    q = torch.tensor([0.4, -0.3, 0.2, 0.1])
    points = voxel_grid(0.3, 24)
    full = predicted_occupancy(module, q, points, 0.5)
    asked_full, field.points = field.points, 0
    grid = occupancy_grid(field, q[None], 0.3, 16, 1e-4, 1, activation="relu")
    field.points = 0
    skipped = predicted_occupancy(module, q, points, 0.5, occupancy=grid)
    assert int(full.sum()) > 0 and torch.equal(skipped, full)
    assert field.points < asked_full / 3  # only points in the ball's (dilated) cells were asked


@pytest.mark.parametrize("injection", ["trunk", "every_layer", "gated"])
def test_flat_field_without_gradient_equals_the_flat_field_with_it(injection):
    torch.manual_seed(0)
    field = FFKSMField(width=16, num_frequencies=3, n_joints=4, kinematic_injection=injection)
    q = torch.rand(3, 4)
    pose = torch.tensor([0, 0, 0, 2, 2, 2, 2])  # pose 1 has no points
    pts = torch.rand(7, 3) - 0.5
    with torch.no_grad():
        s0, v0 = field.forward_points(pts, pose, q)
    s1, v1 = field.forward_points(pts, pose, q)
    assert s1.requires_grad
    torch.testing.assert_close(s0, s1.detach(), rtol=0, atol=1e-6)
    torch.testing.assert_close(v0, v1.detach(), rtol=0, atol=1e-6)
    with torch.no_grad(), pytest.raises(ValueError, match="sorted"):
        field.forward_points(pts, pose.flip(0), q)


def test_silhouettes_of_many_poses_skip_empty_space_with_one_grid(tiny_datamodule):
    """The recording loop's prior: the ball field's silhouettes for many poses, chunk by chunk with one scoring
    grid made from them, equal the coarse-to-fine render of every pose at a fraction of its points; with
    scoring's grid disabled, every sample is evaluated."""
    dm = tiny_datamodule
    q = torch.from_numpy(dm.renders["test"].q[:5])
    m = small_ffksm(dm)
    m.field = BallField()
    reference = m.render_images(q).clamp(0, 1)
    asked = m.field.points
    m.field.points = 0
    many = m.silhouettes_of_poses(q, chunk=2)
    assert many.shape == reference.shape and float(reference.max()) > 0.9
    assert (many - reference).abs().max() < 1e-6
    rendered = m.field.points
    m.field.points = 0
    sc = m.occupancy.scoring
    m.occupancy_grid(reference_poses(q, sc.poses), sc.resolution, sc.threshold, sc.dilation)
    skipped = rendered - m.field.points  # the renders' points, without the grid's own
    assert skipped < 0.2 * asked
    off = small_ffksm(dm, occupancy=dict(scoring=dict(enabled=False)))
    off.field = BallField()
    assert (off.silhouettes_of_poses(q, chunk=2) - reference).abs().max() < 1e-6
    assert off.field.points > 4 * skipped  # every sample of every pose


def test_the_training_grid_is_never_saved_and_a_saved_one_is_dropped_on_resume(tmp_path):
    """The grid remade while training is not in the checkpoint; a checkpoint that holds one still resumes."""
    out = tmp_path / "run"
    cfg = compose_config(out, tmp_path / "cache", [*TINY, "model.module.occupancy.start=2",
                                                   "model.module.occupancy.every=2"])
    train(cfg)
    ckpt = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert not [k for k in ckpt["state_dict"] if "grid" in k]
    with open(out / "csv" / "metrics.csv", newline="") as f:
        assert any(row.get("train/occupied_cells") for row in csv.DictReader(f))  # a grid was made and used
    hp = {k: v for k, v in ckpt["hyper_parameters"].items() if k != "pipeline"}
    module = FFKSMModule(**hp)
    ckpt["state_dict"]["_train_grid.occupied"] = torch.ones(24, 24, 24, dtype=torch.bool)
    check_resumable(module, ckpt, "last.ckpt")
    module.on_load_checkpoint(ckpt)
    module.load_state_dict(ckpt["state_dict"])
    ckpt["state_dict"]["field.extra"] = torch.zeros(3)
    with pytest.raises(ValueError, match="another network"):
        check_resumable(module, ckpt, "last.ckpt")
