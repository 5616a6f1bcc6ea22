"""The simulated arm as a LightningDataModule: valid poses, renders cached on disk, frames made on the fly."""

from __future__ import annotations

import lightning as L
import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from torch.utils.data import DataLoader

from selfmodel.data.cache import RenderSet, load_or_build
from selfmodel.data.dataset import CompositedDataset, EpochSampler
from selfmodel.data.seeding import sample_seed
from sim import source_fingerprint
from sim.arm import ArmSimulator
from sim.camera_file import camera_from_config
from sim.robot import RobotOptions, check_virtual_frame, options_from_config, robot_fingerprint

SPLIT_NAMES = ("train", "val", "test")


def _check_count(name: str, value: int, minimum: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"data.{name} must be an integer >= {minimum}, got {value!r}")
    return value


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


class SimDataModule(L.LightningDataModule):
    """Frames of the simulated arm (the project's 4-DOF arm, or any robot file with ``robot``).

    Args:
        variant: robot variant (``intact`` or a damaged one, see ``sim.variants``).
        robot, package_dirs, joints, joint_limits, rest, mask_base, variant_link, ee_body: which robot
            (``sim.robot.options_from_config``; docs/robots.md). ``robot`` None: the project's arm.
        camera: ``sim.camera.CameraSpec`` fields of the camera (None: FFKSM's, 1 m along +x).
        resolution: square image side in pixels.
        n_train, n_val, n_test: valid poses per split (FFKSM: 8,000 / 2,000 / 2,000).
        seed: seeds the poses and every per-sample random stream.
        cache_dir: where clean renders are cached (None: no cache).
        background, noise: instantiated ``background`` and ``noise`` configs (None: white, clean).
        val_subset: validation during training uses the first ``val_subset`` val poses (all at the end).
        motion_cue: add a ``reference`` frame to every sample.
        fresh_each_epoch: True: every training epoch draws new backgrounds and corruptions; False: a fixed
            set of frames (each pose corrupted once, as in FFKSM's and the paper's datasets), made once and
            kept in memory.
        camera: the path of a camera YAML (``selfmodel-camera/1``, e.g. from ``hardware``'s calibration) to
            render from, mapped to the square ``resolution`` image as ``sim.camera.CameraSpec.with_resolution``
            says (lens distortion is not rendered); None: FFKSM's camera.
    """

    def __init__(
        self,
        variant: str = "intact",
        resolution: int = 100,
        n_train: int = 8000,
        n_val: int = 2000,
        n_test: int = 2000,
        seed: int = 0,
        cache_dir: str | None = ".cache/renders",
        background=None,
        noise=None,
        batch_size: int = 32,
        eval_batch_size: int = 64,
        num_workers: int = 0,
        val_subset: int | None = 64,
        motion_cue: bool = False,
        progress: bool = True,
        fresh_each_epoch: bool = True,
        robot: str | None = None,
        package_dirs: list[str] | None = None,
        joints: list[str] | None = None,
        joint_limits: list | None = None,
        rest: list[float] | None = None,
        mask_base: bool | None = None,
        variant_link: str | None = None,
        ee_body: str | None = None,
        camera: str | None = None,
    ) -> None:
        super().__init__()
        self.robot = options_from_config(robot, variant, variant_link, joints, joint_limits, rest, mask_base,
                                         package_dirs or (), ee_body)
        _check_count("resolution", resolution, 8)
        for name, value in (("n_train", n_train), ("n_val", n_val), ("n_test", n_test)):
            _check_count(name, value, 1)
        _check_count("batch_size", batch_size, 1)
        self.variant, self.resolution, self.seed = variant, resolution, seed
        self.counts = {"train": n_train, "val": n_val, "test": n_test}
        self.cache_dir = cache_dir
        self.background, self.noise = background, noise
        self.batch_size, self.eval_batch_size, self.num_workers = batch_size, eval_batch_size, num_workers
        self.val_subset, self.motion_cue, self.progress = val_subset, motion_cue, progress
        self.fresh_each_epoch = fresh_each_epoch
        self.camera_spec = camera_from_config(camera, "data.camera")  # None: FFKSM's camera
        self._datasets: dict[str, CompositedDataset] = {}
        self.renders: dict[str, RenderSet] = {}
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

    @property
    def workspace_radius(self) -> float:
        return float(self.simulator.workspace[1])

    @property
    def renders_scenes(self) -> bool:
        """True when the background renders whole scenes (``background=scene``) instead of being pasted."""
        return bool(getattr(self.background, "renders_scenes", False))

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

    # -- Lightning hooks -----------------------------------------------------------------------------------
    def prepare_data(self) -> None:
        self.setup()

    def setup(self, stage: str | None = None) -> None:
        for split in SPLIT_NAMES:
            if split in self.renders:
                continue
            spec = self.render_spec(split)
            renders, built = load_or_build(
                self.cache_dir,
                spec,
                lambda s=split: self._render(s),
            )
            if built:
                self.rendered_splits.append(split)
            self.renders[split] = renders

    def dataset(self, split: str, motion_cue: bool | None = None) -> CompositedDataset:
        """The split's dataset; with ``fresh_each_epoch=False`` one instance per split, so its kept frames
        serve every loader (training, then scoring)."""
        self.setup()
        motion_cue = self.motion_cue if motion_cue is None else motion_cue
        key = f"{split}/{motion_cue}"
        if key in self._datasets:
            return self._datasets[key]
        ds = CompositedDataset(
            self.renders[split],
            split,
            self.seed,
            background=None if self.renders_scenes else self.background,  # scenes are in the renders
            noise=self.noise,
            motion_cue=motion_cue,
            fresh_each_epoch=self.fresh_each_epoch,
        )
        if not self.fresh_each_epoch:
            self._datasets[key] = ds
        return ds

    def _loader(self, dataset, batch_size: int, shuffle: bool, limit: int | None = None) -> DataLoader:
        n = len(dataset) if limit is None else min(limit, len(dataset))
        return DataLoader(
            dataset,
            batch_size=batch_size,
            sampler=EpochSampler(n, shuffle=shuffle, seed=self.seed),
            num_workers=self.num_workers,
            drop_last=shuffle and len(dataset) >= batch_size,
        )

    def loader(self, split: str, batch_size: int | None = None, shuffle: bool = False) -> DataLoader:
        """A loader over a whole split in a fixed order (epoch 0), e.g. for scoring."""
        return self._loader(self.dataset(split), batch_size or self.eval_batch_size, shuffle)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.dataset("train"), self.batch_size, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.dataset("val"), self.eval_batch_size, shuffle=False, limit=self.val_subset)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.dataset("test"), self.eval_batch_size, shuffle=False)
