"""The FFKSM field: (query point, joint angles) -> (density, visibility).

Layout as in FFKSM: a coordinate encoder on the positional encoding of xyz, a kinematic encoder on the
positional encoding of the joint angles, and a prediction network on their concatenation. With the
virtual-frame prior the first two joints (yaw about z, pitch about y, both through the origin) are not learned:
the query points are rotated into the frame after those joints, and only joints 2 and 3 enter the kinematic
encoder.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from selfmodel.encoding import encoded_dim, positional_encoding


def rotate_into_virtual_frame(points: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Express world points in the frame that joints 0 (yaw, z) and 1 (pitch, y) carry.

    Args:
        points: (P, N, 3) world points, grouped by pose.
        q: (P, 4) joint angles, radians.
    Returns:
        (P, N, 3) points p' = R_y(q1)^T R_z(q0)^T p.
    """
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


KINEMATIC_INJECTIONS = ("trunk", "every_layer", "gated")


class FFKSMField(nn.Module):
    """The self-model's networks.

    Args:
        width: hidden width (128 in FFKSM; 64 is the CPU default).
        num_frequencies: positional-encoding octaves for points and joints (10 in FFKSM, identity included).
        joint_frequencies: octaves for the joint angles only (default: ``num_frequencies``).
        virtual_frame_prior: rotate query points by joints 0 and 1 instead of learning them.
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
    ) -> None:
        super().__init__()
        if kinematic_injection not in KINEMATIC_INJECTIONS:
            raise ValueError(
                f"field kinematic_injection must be one of {KINEMATIC_INJECTIONS}, got {kinematic_injection!r}"
            )
        self.kinematic_injection = kinematic_injection
        self.num_frequencies = num_frequencies
        self.joint_frequencies = num_frequencies if joint_frequencies is None else joint_frequencies
        self.virtual_frame_prior = virtual_frame_prior
        self.joint_scale = joint_scale
        n_joints = 2 if virtual_frame_prior else 4
        coord_in = encoded_dim(3, num_frequencies)
        kin_in = encoded_dim(n_joints, self.joint_frequencies)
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

    # -- pieces -------------------------------------------------------------------------------------------
    def kinematic_input(self, q: torch.Tensor) -> torch.Tensor:
        joints = q[:, 2:] if self.virtual_frame_prior else q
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
        return rotate_into_virtual_frame(points, q) if self.virtual_frame_prior else points

    # -- forward ------------------------------------------------------------------------------------------
    def forward(self, points: torch.Tensor, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Density and visibility logits.

        Args:
            points: (P, N, 3) world points for P poses.
            q: (P, 4) joint angles, radians.
        Returns:
            sigma (P, N) raw density, vis (P, N) visibility logit.
        """
        width = self.trunk.out_features
        p, n, _ = points.shape
        biases = self.pose_biases(q)
        lin1, lin2 = self.coord_encoder[0], self.coord_encoder[2]
        mid, last = self.head[1], self.head[3]
        x = positional_encoding(self.query_points(points, q), self.num_frequencies)  # (P, N, C)
        # Every per-pose term rides as the bias of a batched product (one pass per layer). The coordinate
        # encoder's last layer and the trunk's coordinate half are two linear maps in a row: one matrix (exact).
        w1 = lin1.weight.T.expand(p, -1, -1)
        b1 = lin1.bias.expand(p, 1, -1)
        if "gate" in biases:  # (W x + b) * g = (W * g) x + b * g
            w1 = w1 * biases["gate"][:, None, :]
            b1 = b1 * biases["gate"][:, None, :]
        if "coord" in biases:
            b1 = b1 + biases["coord"][:, None, :]
        h = torch.relu_(torch.baddbmm(b1.contiguous(), x, w1))  # a stride-0 bias is several times slower
        w_coord = self.trunk.weight[:, :width]
        fused_w = w_coord @ lin2.weight
        b2 = (lin2.bias @ w_coord.T + biases["trunk"])[:, None, :]
        h = torch.relu_(torch.baddbmm(b2, h, fused_w.T.expand(p, -1, -1)))
        b3 = mid.bias.expand(p, 1, -1)
        if "head" in biases:
            b3 = b3 + biases["head"][:, None, :]
        h = torch.relu_(torch.baddbmm(b3.contiguous(), h, mid.weight.T.expand(p, -1, -1)))
        out = torch.addmm(last.bias, h.reshape(p * n, -1), last.weight.T).reshape(p, n, 2)
        return out[..., 0], out[..., 1]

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
