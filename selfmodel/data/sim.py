"""The simulated arm as a data module: valid poses, renders cached on disk, frames made on the fly.

Why: the simulator is the one source with ground truth (masks, surface points, the end-effector), so it is what
trains and scores the self-model by default. What is its own here: the robot (the project's arm or a robot file),
the poses drawn from the seed, the renders (white wall, or whole scenes with ``background=scene``) and their cache
keyed by everything that shapes a frame; the settings, dataset and loaders it shares with recorded and file data
come from :class:`selfmodel.data.frame_module.FrameDataModule`.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Unpack

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from selfmodel.base.locations import expand_location
from selfmodel.data.cache import RenderSet, cache_path, check_capacity, load_or_build
from selfmodel.data.frame_module import SPLIT_NAMES, FrameDataModule, FrameSettings, rounded
from selfmodel.data.seeding import sample_seed
from sim import source_fingerprint
from sim.arm import ArmSimulator
from sim.camera_file import camera_from_config
from sim.robot import ARM_XML, RobotOptions, check_virtual_frame, options_from_config, robot_fingerprint
from sim.robot_files import robot_file_text

__all__ = ["SPLIT_NAMES", "SimDataModule", "render_poses", "robot_digest"]

_ASSET = re.compile(r'(?:filename|file)="([^"]+)"')


def robot_digest(options: RobotOptions) -> str:
    """A short hash of the robot a simulator builds, by content (where its files are plays no part): the robot
    file (the project's arm.xml, or the URDF / MJCF with each mesh it names replaced by the mesh's own hash),
    and the options that change its silhouettes (the rest pose, the base in the mask). The damage variant is
    left out: it is a fingerprint entry of its own."""
    if options.is_default_arm:
        text = ARM_XML.read_text()
    else:
        text = robot_file_text(options.path, options.package_dirs)

        def mesh(match: re.Match) -> str:
            path = Path(match.group(1))
            return f'file="{hashlib.sha256(path.read_bytes()).hexdigest()}"' if path.is_file() else match.group(0)

        text = _ASSET.sub(mesh, text)
    digest = hashlib.sha256(text.encode())
    digest.update(repr((options.rest, options.mask_base, options.joints)).encode())
    return digest.hexdigest()[:16]


def render_poses(simulator, q: np.ndarray, progress: bool = True, label: str = "rendering") -> RenderSet:
    """Render every pose of ``q`` (N, n_joints) with ``simulator``; a progress bar while it runs."""
    n = len(q)
    h = w = simulator.resolution
    rgb = np.empty((n, h, w, 3), np.uint8)
    robot = np.empty((n, h, w), bool)
    geom = np.empty((n, h, w), bool)
    ee = np.empty((n, 3), np.float32)
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=not progress,
        transient=True,
    ) as bar:
        task = bar.add_task(label, total=n)
        for k in range(n):
            out = simulator.render(q[k])
            rgb[k], robot[k], geom[k] = out.rgb, out.robot_mask, out.geometry_mask
            ee[k] = simulator.end_effector(q[k])
            bar.advance(task)
    return RenderSet(q=q.astype(np.float32), rgb=rgb, robot_mask=robot, geometry_mask=geom, ee=ee)


class SimDataModule(FrameDataModule):
    """Frames of the simulated arm (the project's 4-DOF arm, or any robot file with ``robot``).

    Args:
        variant: robot variant (``intact`` or a damaged one, see :mod:`sim.damage`).
        resolution: square image side in pixels.
        n_train, n_val, n_test: valid poses per split (FFKSM: 8,000 / 2,000 / 2,000).
        cache_dir: where clean renders are cached (None: no cache).
        robot, package_dirs, joints, joint_limits, rest, mask_base, variant_link, ee_body: which robot
            (``sim.robot.options_from_config``; docs/robots.md). ``robot`` None: the project's arm.
        camera: the path of a camera YAML (``selfmodel-camera/1``, e.g. from ``hardware``'s calibration) to
            render from, mapped to the square ``resolution`` image as ``sim.camera.CameraSpec.with_resolution``
            says (lens distortion is not rendered); None: FFKSM's camera, 1 m along +x.
        settings: seed, batch sizes, background, noise, ...: :class:`~selfmodel.data.frame_module.FrameSettings`
            (the seed also draws the poses; background and noise None: white, clean).
    """

    def __init__(
        self,
        variant: str = "intact",
        resolution: int = 100,
        n_train: int = 8000,
        n_val: int = 2000,
        n_test: int = 2000,
        cache_dir: str | None = ".cache/renders",
        robot: str | None = None,
        package_dirs: list[str] | None = None,
        joints: list[str] | None = None,
        joint_limits: list | None = None,
        rest: list[float] | None = None,
        mask_base: bool | None = None,
        variant_link: str | None = None,
        ee_body: str | None = None,
        camera: str | None = None,
        **settings: Unpack[FrameSettings],
    ) -> None:
        self.robot = options_from_config(robot, variant, variant_link, joints, joint_limits, rest, mask_base,
                                         package_dirs or (), ee_body)
        super().__init__(resolution, {"train": n_train, "val": n_val, "test": n_test}, **settings)
        self.variant = variant
        if cache_dir is not None and not str(cache_dir).strip():
            raise ValueError("data.cache_dir is empty: give a folder, or null for no render cache")
        self.cache_dir = None if cache_dir is None else str(expand_location(cache_dir))  # ~ and $VAR expanded
        self.camera_spec = camera_from_config(camera, "data.camera")  # None: FFKSM's camera
        self.rendered_splits: list[str] = []  # the splits this instance had to render (empty: all cached)
        self._simulator = None

    # -- the simulator -------------------------------------------------------------------------------------
    @property
    def simulator(self):
        if self._simulator is None:
            cam = None if self.camera_spec is None else self.camera_spec.undistorted()
            self._simulator = ArmSimulator(self.variant, self.resolution, camera=cam, robot=self.robot)
        return self._simulator

    @property
    def n_joints(self) -> int:
        """How many joint angles ``q`` holds."""
        return int(self.simulator.n_joints)

    @property
    def joint_limits(self) -> np.ndarray:
        """(n_joints, 2) [lo, hi] radians."""
        return np.asarray(self.simulator.joint_limits)

    @property
    def static_in_mask(self) -> bool:
        """Whether the masks include parts that never move (the base of a robot file with ``mask_base``)."""
        return bool(self.robot.mask_base)

    def virtual_frame(self):
        """``sim.robot.VirtualFrameCheck`` from the robot's kinematics: may the self-model rotate query
        points by joints 0 and 1?"""
        return check_virtual_frame(self.simulator.model, self.simulator.joints)

    @property
    def camera(self):
        return self.simulator.camera

    data_kind = "sim"

    def fingerprint(self) -> dict:
        """:meth:`FrameDataModule.fingerprint` with the robot: its content hash and file, its joints by name, their
        limits, and the damage variant."""
        sim = self.simulator
        default = self.robot.is_default_arm
        return {
            **super().fingerprint(),
            "robot": robot_digest(self.robot),
            "robot_file": "the project's arm (sim/arm.xml)" if default else Path(self.robot.path).name,
            "joints": [str(n) for n in sim.joint_names],
            "joint_limits": rounded(np.asarray(sim.joint_limits, dtype=float).tolist()),
            "variant": self.variant,
        }

    @property
    def workspace_radius(self) -> float:
        return float(self.simulator.workspace[1])

    def _render(self, split: str) -> RenderSet:
        if self.renders_scenes:
            return self.background.render_split(self.simulator, self.poses(split), split, self.seed, self.progress)
        return render_poses(self.simulator, self.poses(split), self.progress, f"rendering {split}")

    def render_spec(self, split: str) -> dict:
        sim = self.simulator
        scene = {"scene": self.background.cache_spec()} if self.renders_scenes else {}
        default = self.robot == RobotOptions(variant=self.variant)
        robot = {} if default else {"robot": robot_fingerprint(self.robot)}
        return {
            **scene,
            **robot,
            "variant": self.variant,
            "model_hash": source_fingerprint(),
            "camera": repr(sim.camera),
            "resolution": self.resolution,
            "seed": self.seed,
            "split": split,
            "count": self.counts[split],
        }

    def poses(self, split: str) -> np.ndarray:
        return self.simulator.sample_valid_poses(
            self.counts[split], rng=sample_seed(self.seed, split, 0, stream=99)
        )

    # -- setup and loaders -----------------------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        missing = [split for split in SPLIT_NAMES if split not in self.renders]
        if not missing:
            return
        specs = {split: self.render_spec(split) for split in missing}
        cached = {s for s in missing if self.cache_dir is not None and cache_path(self.cache_dir, specs[s]).is_file()}
        check_capacity(self.cache_dir, {s: self.counts[s] for s in missing}, cached, self.resolution,
                       self.n_joints, body=self.renders_scenes)  # before any pose is drawn or rendered
        for split in missing:
            spec = specs[split]
            renders, built = load_or_build(
                self.cache_dir,
                spec,
                lambda s=split: self._render(s),
            )
            if built:
                self.rendered_splits.append(split)
            self.renders[split] = renders
