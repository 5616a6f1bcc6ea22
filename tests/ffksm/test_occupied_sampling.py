"""Depths spread over the occupied cells of each ray (model.module.renderer.sampling=occupied)."""

import pytest
import torch

from selfmodel.ffksm.module import FFKSMModule
from selfmodel.ffksm.occupancy import OccupancyGrid, cell_centres
from selfmodel.ffksm.samplers import SphereSampler, occupied_depths
from sim.camera_file import camera_to_mapping


def small_ffksm(dm, renderer_overrides: dict | None = None, **kw) -> FFKSMModule:
    """tests.helpers.small_ffksm with renderer settings on top."""
    renderer = dict(num_samples=12, workspace_radius=dm.workspace_radius, activation="softplus")
    return FFKSMModule(camera=camera_to_mapping(dm.camera), field=dict(width=32, num_frequencies=6, density_bias=-3.0),
                       renderer={**renderer, **(renderer_overrides or {})}, **kw)


def test_occupied_depths_lie_in_the_occupied_bins_evenly():
    occ = torch.zeros(3, 10, dtype=torch.bool)
    occ[0, 2:4] = True  # one interval
    occ[1, [1, 7]] = True  # two apart
    depths = occupied_depths(torch.zeros(3), torch.full((3,), 10.0), occ, 8, jitter=False)
    assert torch.all((depths[0] > 2) & (depths[0] < 4))
    assert torch.allclose(depths[0], 2 + (torch.arange(8) + 0.5) / 4)  # 8 samples over 2 m: 0.25 m apart
    assert ((depths[1] > 1) & (depths[1] < 2)).sum() == 4 and ((depths[1] > 7) & (depths[1] < 8)).sum() == 4
    assert torch.allclose(depths[2], (torch.arange(8) + 0.5) * 10 / 8)  # none occupied: the whole segment
    jittered = occupied_depths(torch.zeros(3), torch.full((3,), 10.0), occ, 8,
                               generator=torch.Generator().manual_seed(0))
    assert torch.all((jittered[0] >= 2) & (jittered[0] <= 4)) and torch.all(jittered.diff(dim=-1) >= 0)


def test_a_ray_through_no_occupied_cell_is_a_miss_unless_it_falls_back():
    s = SphereSampler(8, 0.3, 0.6, 1.4, march_steps=32)
    o = torch.tensor([[[1.0, 0, 0], [1.0, 0, 0]]])
    d = torch.tensor([[[-1.0, 0, 0], [-1.0, 0.1, 0]]])
    d = d / d.norm(dim=-1, keepdim=True)
    near_axis = lambda pts: pts[..., 1].abs() < 0.01  # occupied: a slab about y = 0  # noqa: E731
    samples = s(o, d, jitter=False, occupied=near_axis)
    assert samples.hit.tolist() == [[True, False]]
    assert torch.all(samples.points[0, 0, :, 1].abs() < 0.01)
    kept = s(o, d, jitter=False, occupied=near_axis, fallback=torch.tensor([[False, True]]))
    assert kept.hit.tolist() == [[True, True]]


def test_occupied_sampling_puts_every_sample_where_the_grid_is(tiny_datamodule):
    """A grid of one small cube: skipping evaluates the few uniform samples inside it, occupied sampling puts all
    of them there, so the same field sums more along every ray through the cube and nothing elsewhere."""
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=0, occupancy=dict(enabled=True))
    q = torch.from_numpy(dm.renders["train"].q[:2])
    r = float(m.sampler.radius)
    cube = OccupancyGrid((cell_centres(r, 16).abs() < 0.05).all(-1), r)
    skipped = m.render_images(q, coarse_to_fine=False, occupancy=cube)
    m.sampling = "occupied"
    placed = m.render_images(q, coarse_to_fine=False, occupancy=cube)
    assert torch.all(placed >= skipped - 1e-6)
    assert float((placed - skipped).max()) > 0.1
    # every ray that met the cube still does, and rays whose short chord the uniform samples stepped over too
    assert torch.all((placed > 0) | (skipped == 0)) and int((placed > 0).sum()) > int((skipped > 0).sum())


def test_a_training_step_with_occupied_sampling_trains(tiny_datamodule):
    dm = tiny_datamodule
    m = small_ffksm(dm, warmup_steps=0, occupancy=dict(enabled=True, start=0, every=1, resolution=8),
                    renderer_overrides=dict(sampling="occupied"))
    m.log = lambda *args, **kwargs: None
    batch = next(iter(dm.train_dataloader()))
    loss = m.training_step(batch, 0)
    loss.backward()
    assert torch.isfinite(loss) and all(p.grad is not None for p in m.field.parameters())


def test_occupied_sampling_is_refused_without_the_training_grid_or_with_nerf(tiny_datamodule):
    with pytest.raises(ValueError, match="occupancy.enabled=true"):
        small_ffksm(tiny_datamodule, renderer_overrides=dict(sampling="occupied"))
    with pytest.raises(ValueError, match="renderer.mode=ffksm or max"):
        small_ffksm(tiny_datamodule, occupancy=dict(enabled=True), renderer_overrides=dict(sampling="occupied",
                                                                                            mode="nerf"))
    with pytest.raises(ValueError, match="sampling must be one of"):
        small_ffksm(tiny_datamodule, renderer_overrides=dict(sampling="dense"))
