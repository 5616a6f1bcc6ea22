"""Which joint convention fits the data: a visual-hull check of the virtual frame, run before training.

Why: FFKSM's virtual frame rotates query points by two joints (a yaw, then a pitch through the origin), which
only helps when the data's joints turn that way, with those signs and in that order; with another convention
the field must undo the wrong rotation and ends as a haze averaged over rotations (1.84x the nearest
neighbour on FFKSM's own robot). A data file carries no kinematics, so the convention is checked on the data.

The check needs no training. Whatever is rigid in the frame the two joints carry (the link after them, the
servo on it) projects inside the silhouette in every frame *when the frame is right*: a silhouette has no
occlusion. So for each candidate convention a voxel grid in that frame is carried to the world by every
frame's two angles, projected into its mask, and the voxels inside the mask in at least ``agreement`` of the
frames are counted (pixels that never change, a base, are left out). The right convention leaves a link-sized
body standing; a wrong one only the small ball around the rotation centre that every candidate keeps, which is
subtracted. The best candidate is taken when it beats the runner-up clearly (``margin``), else none fits and
the self-model runs free-form on all joints.

Example:
    >>> found = check_convention(masks, q, camera, radius=0.3)  # doctest: +SKIP
    >>> found.best.name, found.decided  # doctest: +SKIP
    ('q0 about +z, then q1 about +y', True)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from selfmodel.ffksm.field import rotate_out_of_virtual_frame

_AXES = {"+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0), "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
         "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0)}


@dataclass(frozen=True)
class Convention:
    """A virtual-frame convention: ``joints[0]`` turns about ``axes[0]``, then ``joints[1]`` about ``axes[1]``."""

    joints: tuple[int, int]
    axes: tuple[tuple[float, float, float], tuple[float, float, float]]
    name: str

    def override(self) -> str:
        """The config overrides that set it."""
        ax = [[int(v) for v in a] for a in self.axes]
        return (f"model.module.field.virtual_frame_prior=true +model.module.field.virtual_frame_joints="
                f"[{self.joints[0]},{self.joints[1]}] '+model.module.field.virtual_frame_axes={ax}'")


def candidate_conventions(n_joints: int) -> list[Convention]:
    """Yaw about +-z and pitch about +-y or +-x, for joint orders (0, 1) and (1, 0): 16 candidates."""
    if n_joints < 2:
        return []
    out = []
    for order in ((0, 1), (1, 0)):
        for yaw in ("+z", "-z"):
            for pitch in ("+y", "-y", "+x", "-x"):
                out.append(Convention(order, (_AXES[yaw], _AXES[pitch]),
                                      f"q{order[0]} about {yaw}, then q{order[1]} about {pitch}"))
    return out


@dataclass(frozen=True)
class ConventionCheck:
    """The check's result: ``scores`` (voxels standing, the common ball subtracted) per candidate, best first;
    ``runner_up`` the best candidate that is not the best one's depth mirror."""

    scores: tuple[tuple[Convention, int], ...]
    decided: bool
    voxel_size: float
    runner_up: tuple[Convention, int]
    mirror_score: int

    @property
    def best(self) -> Convention:
        return self.scores[0][0]

    def summary(self) -> str:
        (b, s1), (r, s2) = self.scores[0], self.runner_up
        vol = f"{s1} voxels of {self.voxel_size * 100:.1f} cm stand"
        mirror = f"; its depth mirror, which one camera barely tells apart: {self.mirror_score}"
        if self.decided:
            return f"joint convention: {b.name} fits the data ({vol}{mirror}; next best {r.name}: {s2})"
        return (f"joint convention: none fits clearly (best {b.name}: {vol}; next {r.name}: {s2}); "
                "running free-form on all joints")


def _voxels(radius: float, n: int, device) -> tuple[torch.Tensor, float]:
    c = (torch.arange(n, dtype=torch.float32, device=device) + 0.5) / n * 2 * radius - radius
    x, y, z = torch.meshgrid(c, c, c, indexing="ij")
    pts = torch.stack([x, y, z], -1).reshape(-1, 3)
    return pts[pts.norm(dim=1) <= radius], 2 * radius / n


@torch.no_grad()
def standing_voxels(
    masks: torch.Tensor, static: torch.Tensor, q: torch.Tensor, camera, voxels: torch.Tensor,
    convention: Convention, agreement: float = 0.9, chunk: int = 8,
) -> torch.Tensor:
    """(V,) bool: voxels (V, 3) of a convention's frame inside the masks in >= ``agreement`` of the frames
    where they land on a pixel that changes (and at least half of all frames).

    Voxels are dropped as soon as their misses rule them out, so most of the grid costs a few frames.

    Args:
        masks: (B, H*W) bool silhouettes; static: (H*W,) bool pixels left out; q: (B, J) radians;
        camera: a ``PinholeCamera`` (``project``, ``height``, ``width``).
    """
    axes = torch.tensor(convention.axes, dtype=torch.float32, device=voxels.device)
    alive = torch.arange(len(voxels), device=voxels.device)
    hits = torch.zeros(len(voxels), device=voxels.device)
    counted = torch.zeros(len(voxels), device=voxels.device)
    h, w = camera.height, camera.width
    n = len(q)
    allowed_misses = (1.0 - agreement) * n
    for s in range(0, n, chunk):
        if alive.numel() == 0:
            break
        qs = q[s : s + chunk].float()
        v = voxels[alive]
        # Each frame's rotation from its images of the basis vectors (rows R e_i): world = v @ rows.
        basis = torch.eye(3, device=v.device)[None].expand(len(qs), -1, -1)
        rows = rotate_out_of_virtual_frame(basis, qs, axes, convention.joints)
        world = torch.matmul(v[None], rows)
        uv = _project(camera, world.reshape(-1, 3)).reshape(len(qs), -1, 2)
        col, row = torch.floor(uv[..., 0]).long(), torch.floor(uv[..., 1]).long()
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        idx = row.clamp(0, h - 1) * w + col.clamp(0, w - 1)
        on = torch.gather(masks[s : s + chunk], 1, idx) & inside
        free = ~static[idx] | ~inside
        hits[alive] += (on & free).sum(0).float()
        counted[alive] += free.sum(0).float()
        misses = counted[alive] - hits[alive]
        alive = alive[misses <= allowed_misses]
    out = torch.zeros(len(voxels), dtype=torch.bool, device=voxels.device)
    keep = (counted[alive] >= 0.5 * n) & (hits[alive] >= agreement * counted[alive].clamp_min(1))
    out[alive[keep]] = True
    return out


def _project(camera, points: torch.Tensor) -> torch.Tensor:
    """(N, 2) pixel coordinates (column, row) of world points (N, 3); ``camera.project`` may also return depth."""
    out = camera.project(points)
    return (out[0] if isinstance(out, tuple) else out).to(points.dtype)


def depth_mirror(convention: Convention, view: tuple[float, float, float]) -> Convention:
    """The convention that a single camera looking along ``view`` cannot tell from ``convention``: the
    mirror image through the plane across the view (a rotation about ``a`` mirrors to one about ``-M a``)."""
    d = torch.tensor(view, dtype=torch.float64)
    d = d / d.norm()
    mirror = torch.eye(3, dtype=torch.float64) - 2 * torch.outer(d, d)
    axes = tuple(tuple(float(round(v, 9)) + 0.0 for v in (-(mirror @ torch.tensor(a, dtype=torch.float64))).tolist())
                 for a in convention.axes)
    return Convention(convention.joints, axes, f"{convention.name} (depth mirror)")


def check_convention(
    masks: torch.Tensor, q: torch.Tensor, camera, radius: float, static: torch.Tensor | None = None,
    grid: int = 40, agreement: float = 0.9, margin: float = 1.5, min_voxels: int = 8,
) -> ConventionCheck:
    """Score every candidate convention on (masks (B, 1, H, W) or (B, H*W), q (B, J)); see the module doc.

    ``camera``: a ``PinholeCamera`` looking at the origin. The best candidate is decided when it has at least
    ``min_voxels`` standing and ``margin`` times the best candidate other than its depth mirror.
    """
    flat = masks.reshape(len(masks), -1) > 0.5
    static = torch.zeros(flat.shape[1], dtype=torch.bool) if static is None else static.reshape(-1).bool()
    voxels, size = _voxels(radius, grid, flat.device)
    cands = candidate_conventions(q.shape[1])
    if not cands:
        raise ValueError(f"the convention check needs 2 or more joints, the data has {q.shape[1]}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small kernels: on a loaded machine more threads are many times slower
    try:
        standing = [standing_voxels(flat, static, q, camera, voxels, c, agreement) for c in cands]
    finally:
        torch.set_num_threads(threads)
    common = torch.stack(standing).all(0)
    scores = [(c, int((st & ~common).sum())) for c, st in zip(cands, standing, strict=True)]
    scores.sort(key=lambda cs: -cs[1])
    view = tuple(-float(v) for v in camera.position)
    mirror = depth_mirror(scores[0][0], view)
    is_mirror = [c.joints == mirror.joints and torch.allclose(torch.tensor(c.axes), torch.tensor(mirror.axes),
                                                                atol=1e-6) for c, _ in scores]
    others = [cs for cs, m in zip(scores[1:], is_mirror[1:], strict=True) if not m]
    mirror_score = next((s for (_, s), m in zip(scores, is_mirror, strict=True) if m), 0)
    best = scores[0][1]
    runner_up = others[0] if others else scores[1]
    decided = best >= min_voxels and best >= margin * max(runner_up[1], 1)
    if decided and mirror_score > 0:
        # The pair differs only through perspective: decide it on a finer grid with stricter agreement,
        # by the voxels one keeps and the other does not.
        fine, _ = _voxels(radius, int(round(grid * 1.4)), flat.device)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            a = standing_voxels(flat, static, q, camera, fine, scores[0][0], 0.97)
            b = standing_voxels(flat, static, q, camera, fine, mirror, 0.97)
        finally:
            torch.set_num_threads(threads)
        if int((b & ~a).sum()) > int((a & ~b).sum()):
            mirror_entry = next(cs for cs, m in zip(scores, is_mirror, strict=True) if m)
            rest = [cs for cs in scores if cs is not mirror_entry]
            mirror_score = scores[0][1]
            scores = [mirror_entry, *rest]
    return ConventionCheck(tuple(scores), decided, size, runner_up, mirror_score)
