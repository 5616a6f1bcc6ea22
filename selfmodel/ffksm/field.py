"""The FFKSM field: (query point, joint angles) -> (density, visibility), for 2 to 7 joints.

Layout as in FFKSM: a coordinate encoder on the positional encoding of xyz, a kinematic encoder on the
positional encoding of the joint angles, and a prediction network on their concatenation. With the
virtual-frame prior two joints (FFKSM: joint 0 a yaw about z, joint 1 a pitch about y, both through the
origin) are not learned: the query points are rotated into the frame after those joints, and only the other
joints enter the kinematic encoder. The axes and which joints they are can be any (``virtual_frame_axes``,
``virtual_frame_joints``), because robots and data sets differ in sign and order conventions.

``virtual_frame_prior="auto"`` with a robot's kinematics (simulated data) is decided when the model is built
(``selfmodel.ffksm.build.resolve_virtual_frame``), so the field gets the fixed layout above. Without them
(npz files, recordings) it leaves the choice to the data: the kinematic encoder then takes every joint,
those of the virtual frame multiplied by zero (the same function class as FFKSM's layout), and the choice,
made once before training (``FFKSMModule``: from the robot's kinematics, or checked on the data by
``selfmodel.ffksm.convention``), lives in buffers that travel with the checkpoint. ``static`` holds the pixels
that never change over the training set (a base, a mount): see ``selfmodel.ffksm.static``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from selfmodel.encoding import encoded_dim, positional_encoding
from selfmodel.ffksm.static import StaticParts

FFKSM_AXES = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0))


def rotate_about_axis(points: torch.Tensor, axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotate points (P, N, 3) by ``angle`` (P,) radians about the unit ``axis`` (3,) through the origin
    (Rodrigues; right-handed)."""
    c, s = torch.cos(angle)[:, None, None], torch.sin(angle)[:, None, None]
    k = axis.to(points.dtype).expand_as(points)
    return points * c + torch.linalg.cross(k, points) * s + k * (points * k).sum(-1, keepdim=True) * (1 - c)


def rotate_into_virtual_frame(
    points: torch.Tensor, q: torch.Tensor, axes: torch.Tensor | None = None, joints: tuple[int, int] = (0, 1)
) -> torch.Tensor:
    """Express world points in the frame that two joints carry (FFKSM: joint 0 a yaw about z, then joint 1 a
    pitch about y, both through the origin).

    Args:
        points: (P, N, 3) world points, grouped by pose.
        q: (P, J) joint angles, radians.
        axes: (2, 3) world axes of the two joints at rest (None: z then y, FFKSM's).
        joints: which entries of ``q`` turn about them.
    Returns:
        (P, N, 3) points p' = R_1(q_b)^T R_0(q_a)^T p.

    Example:
        >>> p = rotate_into_virtual_frame(torch.zeros(1, 5, 3), torch.zeros(1, 4))
    """
    if axes is not None:
        a, b = joints
        p = rotate_about_axis(points, axes[0], -q[:, a])
        return rotate_about_axis(p, axes[1], -q[:, b])
    c0, s0 = torch.cos(q[:, 0])[:, None], torch.sin(q[:, 0])[:, None]
    c1, s1 = torch.cos(q[:, 1])[:, None], torch.sin(q[:, 1])[:, None]
    x, y, z = points.unbind(-1)
    # Undo the yaw.
    xa = c0 * x + s0 * y
    ya = -s0 * x + c0 * y
    # Undo the pitch about y.
    xb = c1 * xa - s1 * z
    zb = s1 * xa + c1 * z
    return torch.stack([xb, ya, zb], dim=-1)


def rotate_out_of_virtual_frame(
    points: torch.Tensor, q: torch.Tensor, axes: torch.Tensor | None = None, joints: tuple[int, int] = (0, 1)
) -> torch.Tensor:
    """The inverse of :func:`rotate_into_virtual_frame`: world points R_0(q_a) R_1(q_b) p of (P, N, 3)."""
    if axes is None:
        axes = torch.tensor(FFKSM_AXES, dtype=points.dtype, device=points.device)
    a, b = joints
    return rotate_about_axis(rotate_about_axis(points, axes[1], q[:, b]), axes[0], q[:, a])


KINEMATIC_INJECTIONS = ("trunk", "every_layer", "gated")
VIRTUAL_FRAME_MODES = (True, False, "auto")


class _PoseBias:
    """Adds per-pose rows (P, C) to the rows (N, C) of points, each point with its pose (``pose`` (N,), sorted
    ascending, as ``nonzero`` of a (P, samples) mask gives it).

    Without a gradient, each pose's row is added in place to its run of points: no gathered (N, C) copy, half
    the memory traffic of a gather and an add (scoring renders hundreds of millions of points). With one, the
    rows are gathered into the product's bias (``addmm``), whose backward is an ``index_add``; the values are
    the same either way (a sum of the same two terms).
    """

    def __init__(self, pose: torch.Tensor, n_poses: int) -> None:
        self.pose = pose
        self.grad = torch.is_grad_enabled()
        if not self.grad:
            if len(pose) > 1 and not bool((pose[1:] >= pose[:-1]).all()):
                raise ValueError("forward_points: pose must be sorted ascending (points grouped by pose)")
            ends = torch.searchsorted(pose, torch.arange(1, n_poses + 1, device=pose.device)).tolist()
            self.runs = [(s, e) for s, e in zip([0, *ends[:-1]], ends, strict=True)]

    def __call__(self, h: torch.Tensor, rows: torch.Tensor, gain: torch.Tensor | None = None) -> torch.Tensor:
        """h * gain[pose] + rows[pose] (gain: (P, C) or None)."""
        if self.grad:
            if gain is not None:
                h = h * gain.index_select(0, self.pose)
            return h + rows.index_select(0, self.pose)
        for p, (s, e) in enumerate(self.runs):
            if e > s:
                if gain is not None:
                    h[s:e].mul_(gain[p])
                h[s:e].add_(rows[p])
        return h

    def linear(self, x: torch.Tensor, weight: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """x @ weight.T + rows[pose]."""
        if self.grad:
            return torch.addmm(rows.index_select(0, self.pose), x, weight.T)
        return self(x @ weight.T, rows)


class FFKSMField(nn.Module):
    """The self-model's networks.

    Args:
        width: hidden width (128 in FFKSM; 64 is the CPU default).
        num_frequencies: positional-encoding octaves for points and joints (10 in FFKSM, identity included).
        joint_frequencies: octaves for the joint angles only (default: ``num_frequencies``).
        n_joints: how many joint angles ``q`` holds (2 to 7).
        virtual_frame_prior: True: rotate query points by two joints instead of learning them (FFKSM's layout:
            the kinematic encoder takes only the other joints); False: free-form on every joint; ``auto``:
            decided before training (see the module docstring), free-form until then.
        virtual_frame_axes: (2, 3) world axes of the virtual frame's joints at rest (default z, y).
        virtual_frame_joints: which two entries of ``q`` they are (default 0, 1).
        density_bias: initial bias of the density output. Slightly positive keeps the density ReLU alive at
            the start; much larger makes every ray's sum of 24+ samples saturate, and the first large gradient
            step then kills the ReLU everywhere (the collapse to an all-black model).
        kinematic_injection: where the kinematic encoding enters. ``trunk`` (FFKSM): concatenated with the
            coordinate encoding before the prediction network, i.e. one per-pose bias on the trunk layer.
            ``every_layer``: also as per-pose biases on the coordinate encoder's hidden layer and the
            prediction network's hidden layer (zero-initialised, so the field starts as FFKSM's). The per-point
            cost is the same; the joints get a path to every nonlinearity.
            ``gated``: ``every_layer`` and a per-pose gain on each coordinate feature, h = relu(f(x) (1 + g(q))
            + b(q)). A product of position and joint features is what a rotation about a joint is
            (x cos q + z sin q); a sum of them can only move thresholds.
    """

    def __init__(
        self,
        width: int = 128,
        num_frequencies: int = 10,
        virtual_frame_prior: bool = True,
        density_bias: float = 0.02,
        joint_scale: float = 2.0 / math.pi,
        joint_frequencies: int | None = None,
        kinematic_injection: str = "trunk",
        n_joints: int = 4,
        virtual_frame_axes: list | None = None,
        virtual_frame_joints: tuple[int, int] = (0, 1),
    ) -> None:
        super().__init__()
        if virtual_frame_prior not in VIRTUAL_FRAME_MODES:
            raise ValueError(f"field virtual_frame_prior must be true, false or auto, got {virtual_frame_prior!r}")
        if isinstance(n_joints, bool) or not isinstance(n_joints, int) or not 1 <= n_joints <= 7:
            raise ValueError(f"field n_joints must be an int from 1 to 7, got {n_joints!r}")
        joints_vf = tuple(int(j) for j in virtual_frame_joints)
        if virtual_frame_prior is not False and (len(joints_vf) != 2 or len(set(joints_vf)) != 2
                                                 or not all(0 <= j < n_joints for j in joints_vf)):
            raise ValueError(f"field virtual_frame_joints must be two different joints of {n_joints}, got "
                             f"{list(virtual_frame_joints)}")
        if virtual_frame_prior is True and n_joints < 2:
            raise ValueError(f"the virtual-frame prior needs 2 or more joints, the data has {n_joints}")
        if kinematic_injection not in KINEMATIC_INJECTIONS:
            raise ValueError(
                f"field kinematic_injection must be one of {KINEMATIC_INJECTIONS}, got {kinematic_injection!r}"
            )
        self.kinematic_injection = kinematic_injection
        self.num_frequencies = num_frequencies
        self.joint_frequencies = num_frequencies if joint_frequencies is None else joint_frequencies
        self.virtual_frame_mode = virtual_frame_prior
        self.n_joints = n_joints
        self.joint_scale = joint_scale
        axes = torch.tensor(FFKSM_AXES if virtual_frame_axes is None else virtual_frame_axes, dtype=torch.float32)
        if axes.shape != (2, 3) or not torch.isfinite(axes).all() or (axes.norm(dim=1) < 1e-6).any():
            raise ValueError(f"field virtual_frame_axes must be two nonzero 3-vectors, got {virtual_frame_axes!r}")
        self.register_buffer("vf_axes", axes / axes.norm(dim=1, keepdim=True))
        self.register_buffer("vf_joints", torch.tensor(joints_vf if len(joints_vf) == 2 else (0, 1)))
        # auto: whether the choice is made (vf_decided) and what it is (vf_on); fixed modes are decided.
        self.register_buffer("vf_on", torch.tensor(virtual_frame_prior is True))
        self.register_buffer("vf_decided", torch.tensor(virtual_frame_prior != "auto"))
        self.static = StaticParts()
        if virtual_frame_prior is True:
            self._kin_joints = [j for j in range(n_joints) if j not in joints_vf]
        else:
            self._kin_joints = list(range(n_joints))
        coord_in = encoded_dim(3, num_frequencies)
        kin_in = encoded_dim(max(1, len(self._kin_joints)), self.joint_frequencies)
        self.coord_encoder = nn.Sequential(nn.Linear(coord_in, width), nn.ReLU(), nn.Linear(width, width))
        self.kin_encoder = nn.Sequential(nn.Linear(kin_in, width), nn.ReLU(), nn.Linear(width, width))
        self.trunk = nn.Linear(2 * width, width)
        self.head = nn.Sequential(nn.ReLU(), nn.Linear(width, 32), nn.ReLU(), nn.Linear(32, 2))
        extra = {"every_layer": ("coord", "head"), "gated": ("coord", "head", "gate")}.get(kinematic_injection, ())
        if extra:
            self.kin_to_coord = nn.Linear(width, width)
            self.kin_to_head = nn.Linear(width, self.head[1].out_features)
        if "gate" in extra:
            self.kin_to_gate = nn.Linear(width, width)
        for name in extra:
            layer = getattr(self, f"kin_to_{name}")
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        with torch.no_grad():
            self.head[-1].bias[0] = density_bias

    # -- the virtual frame ----------------------------------------------------------------------------------
    @property
    def virtual_frame_prior(self) -> bool:
        """Whether query points are rotated into the virtual frame (tasks read it)."""
        return bool(self.vf_on)

    def _default_frame(self) -> bool:
        return bool(torch.equal(self.vf_axes.cpu(), torch.tensor(FFKSM_AXES))) and self.vf_joints.tolist() == [0, 1]

    def set_virtual_frame(self, axes=None, joints: tuple[int, int] = (0, 1)) -> None:
        """Decide an ``auto`` field: rotate by ``joints`` about ``axes`` (2, 3), or free-form with ``axes``
        None. A fixed field (True/False) cannot change its layout."""
        if self.virtual_frame_mode != "auto":
            raise ValueError(f"this field's virtual frame is fixed ({self.virtual_frame_mode}); use auto to choose")
        with torch.no_grad():
            if axes is not None:
                a = torch.as_tensor(axes, dtype=torch.float32).reshape(2, 3)
                self.vf_axes.copy_(a / a.norm(dim=1, keepdim=True))
                self.vf_joints.copy_(torch.as_tensor(joints))
            self.vf_on.fill_(axes is not None)
            self.vf_decided.fill_(True)

    def describe_virtual_frame(self) -> str:
        if not self.virtual_frame_prior:
            return f"free-form on all {self.n_joints} joints"
        a, b = self.vf_joints.tolist()
        ax = [[round(v, 3) for v in row] for row in self.vf_axes.tolist()]
        return f"virtual frame: joint {a} about {ax[0]}, then joint {b} about {ax[1]}"

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        # A checkpoint without the virtual-frame buffers holds FFKSM's fixed layout (joints 0 and 1 rotate the points).
        for name in ("vf_axes", "vf_joints", "vf_on", "vf_decided"):
            state_dict.setdefault(prefix + name, getattr(self, name).clone())
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    # -- pieces -------------------------------------------------------------------------------------------
    def kinematic_input(self, q: torch.Tensor) -> torch.Tensor:
        if self.virtual_frame_mode == "auto":
            joints = q
            if bool(self.vf_on):
                keep = torch.ones(q.shape[1], dtype=q.dtype, device=q.device)
                keep[self.vf_joints] = 0.0
                joints = q * keep
        elif self._kin_joints:
            joints = q[:, self._kin_joints]
        else:  # every joint rides in the virtual frame: a constant input
            joints = torch.zeros(len(q), 1, dtype=q.dtype, device=q.device)
        return positional_encoding(joints * self.joint_scale, self.joint_frequencies)

    def pose_biases(self, q: torch.Tensor) -> dict[str, torch.Tensor]:
        """The kinematic terms, once per pose: ``trunk`` (P, width), the kinematic half of the trunk layer;
        with ``every_layer`` injection also ``coord`` (P, width) and ``head`` (P, 32), with ``gated`` also
        ``gate`` (P, width)."""
        width = self.trunk.out_features
        k = self.kin_encoder(self.kinematic_input(q))
        out = {"trunk": k @ self.trunk.weight[:, width:].T + self.trunk.bias}
        if self.kinematic_injection in ("every_layer", "gated"):
            out["coord"] = self.kin_to_coord(k)
            out["head"] = self.kin_to_head(k)
        if self.kinematic_injection == "gated":
            out["gate"] = 1.0 + self.kin_to_gate(k)
        return out

    def query_points(self, points: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        if not self.virtual_frame_prior:
            return points
        if self._default_axes_cached():
            return rotate_into_virtual_frame(points, q)
        a, b = self.vf_joints.tolist()
        return rotate_into_virtual_frame(points, q, self.vf_axes, (a, b))

    def to_world(self, points: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """World points of points (N, 3) or (P, N, 3) given in the field's own frame, for poses q (P, J)."""
        pts = points[None].expand(len(q), -1, -1) if points.ndim == 2 else points
        if not self.virtual_frame_prior:
            return pts
        a, b = self.vf_joints.tolist()
        return rotate_out_of_virtual_frame(pts, q, self.vf_axes, (a, b))

    def _default_axes_cached(self) -> bool:
        key = (self.vf_axes.data_ptr(), int(self.vf_axes._version), int(self.vf_joints._version))
        if getattr(self, "_axes_key", None) != key:
            self._axes_key, self._axes_default = key, self._default_frame()
        return self._axes_default

    # -- forward ------------------------------------------------------------------------------------------
    def _layer_terms(self, q: torch.Tensor) -> dict[str, torch.Tensor]:
        """Everything of the network that depends on the pose only, once per pose: ``b1`` (P, width), the first
        layer's bias (with its gate applied); ``gate`` (P, width), only with ``gated`` injection; ``w2``
        (width, width), the coordinate encoder's last layer and the trunk's coordinate half as one matrix (two
        linear maps in a row: exact); ``b2`` (P, width) its bias with the kinematic half; ``b3`` (P, 32)."""
        width = self.trunk.out_features
        biases = self.pose_biases(q)
        lin1, lin2, mid = self.coord_encoder[0], self.coord_encoder[2], self.head[1]
        w_coord = self.trunk.weight[:, :width]
        b1 = lin1.bias.expand(len(q), -1)
        terms = {"w2": w_coord @ lin2.weight, "b2": lin2.bias @ w_coord.T + biases["trunk"]}
        if "gate" in biases:  # (W x + b) * g = (W x) * g + b * g
            terms["gate"] = biases["gate"]
            b1 = b1 * biases["gate"]
        terms["b1"] = b1 + biases["coord"] if "coord" in biases else b1
        terms["b3"] = mid.bias + biases["head"] if "head" in biases else mid.bias.expand(len(q), -1)
        return terms

    def forward(self, points: torch.Tensor, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Density and visibility logits.

        Args:
            points: (P, N, 3) world points for P poses.
            q: (P, n_joints) joint angles, radians.
        Returns:
            sigma (P, N) raw density, vis (P, N) visibility logit.
        """
        p, n, _ = points.shape
        t = self._layer_terms(q)
        lin1, mid, last = self.coord_encoder[0], self.head[1], self.head[3]
        x = positional_encoding(self.query_points(points, q), self.num_frequencies)  # (P, N, C)
        # Every per-pose term rides as the bias of a batched product (one pass per layer).
        w1 = lin1.weight.T.expand(p, -1, -1)
        if "gate" in t:
            w1 = w1 * t["gate"][:, None, :]
        h = torch.relu_(torch.baddbmm(t["b1"][:, None, :].contiguous(), x, w1))  # a stride-0 bias is slower
        h = torch.relu_(torch.baddbmm(t["b2"][:, None, :], h, t["w2"].T.expand(p, -1, -1)))
        h = torch.relu_(torch.baddbmm(t["b3"][:, None, :].contiguous(), h, mid.weight.T.expand(p, -1, -1)))
        out = torch.addmm(last.bias, h.reshape(p * n, -1), last.weight.T).reshape(p, n, 2)
        return out[..., 0], out[..., 1]

    def forward_points(
        self, frame_points: torch.Tensor, pose: torch.Tensor, q: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Density and visibility logits at a flat list of points, each with its own pose: the same function as
        :meth:`forward`, for sparse sets of samples (empty-space skipping keeps a different number per pose).

        Args:
            frame_points: (N, 3) points already in the field's own frame (:meth:`query_points`).
            pose: (N,) long, which row of ``q`` each point belongs to, sorted ascending (points grouped by
                pose, as ``nonzero`` of a (P, samples) mask gives them).
            q: (P, n_joints) joint angles, radians.
        Returns:
            sigma (N,) raw density, vis (N,) visibility logit.

        Example:
            >>> f = FFKSMField(width=8, num_frequencies=2, n_joints=4)
            >>> s, v = f.forward_points(torch.zeros(5, 3), torch.zeros(5, dtype=torch.long), torch.zeros(1, 4))
            >>> s.shape
            torch.Size([5])
        """
        t = self._layer_terms(q)
        lin1, mid, last = self.coord_encoder[0], self.head[1], self.head[3]
        x = positional_encoding(frame_points, self.num_frequencies)
        add = _PoseBias(pose, len(q))
        if "gate" in t:
            h = add(x @ lin1.weight.T, t["b1"], gain=t["gate"])
        else:
            h = add.linear(x, lin1.weight, t["b1"])
        h = add.linear(h.relu_(), t["w2"], t["b2"])
        h = add.linear(h.relu_(), mid.weight, t["b3"])
        out = torch.addmm(last.bias, h.relu_(), last.weight.T)
        return out[:, 0], out[:, 1]

    def forward_reference(self, points: torch.Tensor, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The same function written plainly (concatenate, then layer by layer); for tests."""
        x = positional_encoding(self.query_points(points, q), self.num_frequencies)
        k = self.kin_encoder(self.kinematic_input(q))
        h = self.coord_encoder[0](x)
        if self.kinematic_injection == "gated":
            h = h * (1.0 + self.kin_to_gate(k))[:, None, :]
        if self.kinematic_injection in ("every_layer", "gated"):
            h = h + self.kin_to_coord(k)[:, None, :]
        c = self.coord_encoder[2](torch.relu(h))
        t = self.trunk(torch.cat([c, k[:, None, :].expand(-1, points.shape[1], -1)], dim=-1))
        h = self.head[1](torch.relu(t))
        if self.kinematic_injection in ("every_layer", "gated"):
            h = h + self.kin_to_head(k)[:, None, :]
        out = self.head[3](torch.relu(h))
        return out[..., 0], out[..., 1]
