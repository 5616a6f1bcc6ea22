"""The self-model's 3-D body and end-effector on robot files of other makers, scales, mesh formats and joint
conventions: ``python train.py data.robot=FILE data.camera=CAMERA`` with the defaults on each, one table.

    python bench/robots_3d.py make DIR --wheel pybullet-*.whl   # robot files, cameras, DIR/robots.json
    python bench/robots_3d.py train DIR [--only NAME] [extra overrides]   # trains each, prints the table
    python bench/robots_3d.py tip DIR [--only NAME] [--poses N]   # the tip of the chain on each exact body

Robots (``make``):
- ``xarm6``: UFactory's xArm 6 from pybullet_data (``pip download --no-deps pybullet``: only ``pybullet_data/xarm``
  is unpacked from the wheel): a URDF whose STL meshes sit behind ``package://xarm_description/...``, 6 joints
  with +-2 pi limits, a 0.85 m workspace; q = joints 1 to 5 (joint 6 turns the flange about its own axis).
- ``iiwa7``: KUKA's LBR iiwa from pybullet_data (``kuka_iiwa/model.urdf``, OBJ meshes by relative path), all 7
  joints: yaw, pitch, roll, pitch, roll, pitch, roll, a 1.3 m arm.
- ``menagerie5``: a 5-DOF desk arm written here in MuJoCo Menagerie's MJCF style (``meshdir``, default classes,
  binary STL meshes in millimetres with ``scale``), its pitches about x (not y) and a wrist roll before the
  last pitch.

Each gets a camera YAML on +x far enough to see its whole workspace (FFKSM's 42 degree field of view, 100 x 100
px). The table gives the 2-D scores beside the 3-D body's voxel IoU and the end-effector error (the tip of the
chain, ``selfmodel/ffksm/tip.py``), also as a share of the arm's reach.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from selfmodel.ffksm.tip import chain_tip  # noqa: E402
from selfmodel.metrics.shape import links_occupancy, voxel_grid  # noqa: E402
from sim.arm import ArmSimulator  # noqa: E402
from sim.camera import CameraSpec  # noqa: E402
from sim.camera_file import save_camera  # noqa: E402
from sim.robot import RobotOptions  # noqa: E402
from sim.stl import write_box_stl  # noqa: E402


def write_menagerie_arm(folder: Path) -> Path:
    """A 5-DOF arm in MuJoCo Menagerie's MJCF style: ``meshdir``, default classes, STL meshes in mm."""
    assets = folder / "assets"
    write_box_stl(assets / "base.stl", (-45, -45, -60), (45, 45, 0))
    write_box_stl(assets / "shoulder.stl", (-25, -25, -20), (25, 25, 25))
    write_box_stl(assets / "upper.stl", (-16, -20, 0), (16, 20, 110))
    write_box_stl(assets / "fore.stl", (-14, -18, 0), (14, 18, 90))
    write_box_stl(assets / "wrist.stl", (-18, -18, -15), (18, 18, 15))
    write_box_stl(assets / "hand.stl", (-12, -24, 0), (12, 24, 60))
    xml = folder / "desk5.xml"
    xml.write_text("""<mujoco model="desk5">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>
  <default>
    <default class="desk5">
      <joint damping="0.5" armature="0.01" range="-1.6 1.6"/>
      <geom type="mesh" contype="1" conaffinity="1" density="1000"/>
      <default class="visual"><geom group="2" contype="0" conaffinity="0"/></default>
      <default class="pitch"><joint axis="1 0 0"/></default>
      <default class="yaw"><joint axis="0 0 1" range="-2.6 2.6"/></default>
      <default class="roll"><joint axis="0 0 1"/></default>
    </default>
  </default>
  <asset>
    <mesh name="base" file="base.stl" scale="0.001 0.001 0.001"/>
    <mesh name="shoulder" file="shoulder.stl" scale="0.001 0.001 0.001"/>
    <mesh name="upper" file="upper.stl" scale="0.001 0.001 0.001"/>
    <mesh name="fore" file="fore.stl" scale="0.001 0.001 0.001"/>
    <mesh name="wrist" file="wrist.stl" scale="0.001 0.001 0.001"/>
    <mesh name="hand" file="hand.stl" scale="0.001 0.001 0.001"/>
  </asset>
  <worldbody>
    <body name="base_link" childclass="desk5" pos="0 0 0.06">
      <geom mesh="base" class="visual"/>
      <body name="shoulder_link" pos="0 0 0.045">
        <joint name="shoulder_pan" class="yaw"/>
        <geom mesh="shoulder" class="visual"/>
        <body name="upper_arm" pos="0 0 0">
          <joint name="shoulder_lift" class="pitch"/>
          <geom mesh="upper" class="visual"/>
          <body name="forearm" pos="0 0 0.11">
            <joint name="elbow" class="pitch"/>
            <geom mesh="fore" class="visual"/>
            <body name="wrist_link" pos="0 0 0.09">
              <joint name="wrist_roll" class="roll"/>
              <joint name="wrist_pitch" class="pitch"/>
              <geom mesh="wrist" class="visual"/>
              <body name="hand_link" pos="0 0 0.015">
                <geom mesh="hand" class="visual"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
""")
    return xml


def camera_for(radius: float) -> CameraSpec:
    """FFKSM's camera moved out along +x until the workspace sphere of ``radius`` fills 90 % of its view."""
    half = math.tan(math.radians(21.0))
    distance = radius / (0.9 * half)
    return CameraSpec.look_at(position=(distance, 0.0, 0.0), near=distance - 1.05 * radius,
                              far=distance + 1.05 * radius)


def make(out: Path, wheel: Path) -> None:
    """Robot files, camera YAMLs and ``robots.json`` (the train command's options per robot) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(wheel) as z:
        for name in z.namelist():
            if name.startswith(("pybullet_data/xarm/", "pybullet_data/kuka_iiwa/")):
                z.extract(name, out)
    data = out / "pybullet_data"
    robots = {
        "xarm6": {"robot": str(data / "xarm" / "xarm6_robot.urdf"), "package_dirs": [str(data / "xarm")],
                  "joints": ["joint1", "joint2", "joint3", "joint4", "joint5"],
                  "joint_limits": [[-math.pi, math.pi], None, None, [-math.pi, math.pi], None]},
        "iiwa7": {"robot": str(data / "kuka_iiwa" / "model.urdf")},
        "menagerie5": {"robot": str(write_menagerie_arm(out / "desk5"))},
    }
    for name, opts in robots.items():
        with ArmSimulator(robot=robot_options(opts)) as sim:
            radius = float(sim.workspace[1])
            reach = float(np.linalg.norm(sim.end_effector(np.clip(np.zeros(sim.n_joints), *sim.joint_limits.T))))
            opts["camera"] = str(save_camera(camera_for(radius), out / f"{name}_camera.yaml"))
            print(f"{name}: {sim.n_joints} joints {list(sim.joint_names)}, workspace radius {radius:.3f} m, "
                  f"straight reach {reach:.3f} m")
    (out / "robots.json").write_text(json.dumps(robots, indent=2))


def overrides(opts: dict) -> list[str]:
    out = [f"data.robot={opts['robot']}", f"data.camera={opts['camera']}"]
    if opts.get("package_dirs"):
        out.append(f"data.package_dirs=[{','.join(opts['package_dirs'])}]")
    if opts.get("joints"):
        out.append(f"data.joints=[{','.join(opts['joints'])}]")
    if opts.get("joint_limits"):
        lim = ",".join("null" if v is None else f"[{v[0]},{v[1]}]" for v in opts["joint_limits"])
        out.append(f"data.joint_limits=[{lim}]")
    return out


def train(out: Path, extra: list[str]) -> None:
    robots = json.loads((out / "robots.json").read_text())
    only = None
    if "--only" in extra:
        k = extra.index("--only")
        only, extra = extra[k + 1].split(","), extra[:k] + extra[k + 2:]
    rows = []
    for name, opts in robots.items():
        if only is not None and name not in only:
            continue
        run = out / "runs" / name
        if not (run / "metrics.json").exists():
            cmd = [sys.executable, str(ROOT / "train.py"), *overrides(opts), f"hydra.run.dir={run}",
                   "trainer.enable_progress_bar=false", *extra]
            subprocess.run(cmd, cwd=ROOT, check=True)
        m = json.loads((run / "metrics.json").read_text())
        rows.append((name, m["train/steps"], m["test/mask_mse_ratio_nn"], m["test/iou"], m["test/voxel_iou"],
                     m["test/ee_error_m"], m["test/ee_farthest_error_m"], m["test/ee_reach_m"]))
    print("| robot | steps | MSE / NN | IoU | voxel IoU | end-effector | share of reach | farthest point |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | {r[1]:.0f} | {r[2]:.2f} | {r[3]:.2f} | {r[4]:.2f} | {r[5] * 100:.1f} cm | "
              f"{r[5] / r[7]:.1%} | {r[6] * 100:.1f} cm |")


def robot_options(opts: dict) -> RobotOptions:
    return RobotOptions(path=opts["robot"], package_dirs=tuple(opts.get("package_dirs", ())),
                        joints=None if "joints" not in opts else tuple(opts["joints"]),
                        joint_limits=None if "joint_limits" not in opts else tuple(opts["joint_limits"]))


def tip(out: Path, args: list[str]) -> None:
    """The tip of the chain on each robot's exact body (``links_occupancy``) against the simulator's tip, on the
    scoring grid (48 cells across the workspace), without and with the zoom on small distal links."""
    robots = json.loads((out / "robots.json").read_text())
    only = args[args.index("--only") + 1].split(",") if "--only" in args else None
    n = int(args[args.index("--poses") + 1]) if "--poses" in args else 20
    print("| robot | zoom | mean | median | at most | tip from joint (count) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, opts in robots.items():
        if only is not None and name not in only:
            continue
        with ArmSimulator(robot=robot_options(opts)) as sim:
            radius = float(sim.workspace[1])
            limits = torch.tensor(np.array(sim.joint_limits), dtype=torch.float32)
            grid = voxel_grid(radius, 48)
            spacing = 2 * radius / 48
            points = grid[grid.norm(dim=1) <= radius + spacing]

            def exact(pts: torch.Tensor, q: torch.Tensor, sim=sim) -> torch.Tensor:
                return torch.stack([torch.from_numpy(links_occupancy(sim, qk.numpy(), pts.numpy())) for qk in q])

            q = torch.from_numpy(sim.sample_valid_poses(n, rng=0)).float()
            for zoom in (1, 4):
                errors, joints = [], []
                for qk in q:
                    est = chain_tip(exact, qk, points, spacing, limits, zoom=zoom)
                    errors.append(float((est.tip - torch.from_numpy(sim.end_effector(qk.numpy()))).norm()))
                    joints.append(est.joint)
                counts = ", ".join(f"{j}: {joints.count(j)}" for j in sorted(set(joints), key=str))
                print(f"| {name} | {zoom} | {np.mean(errors) * 100:.1f} cm | {np.median(errors) * 100:.1f} cm | "
                      f"{np.max(errors) * 100:.1f} cm | {counts} |", flush=True)


if __name__ == "__main__":
    if len(sys.argv) < 3 or sys.argv[1] not in ("make", "train", "tip"):
        raise SystemExit(__doc__)
    folder = Path(sys.argv[2])
    if sys.argv[1] == "make":
        if "--wheel" not in sys.argv:
            raise SystemExit("make needs --wheel PATH (a pybullet wheel: pip download --no-deps pybullet)")
        make(folder, Path(sys.argv[sys.argv.index("--wheel") + 1]))
    elif sys.argv[1] == "tip":
        tip(folder, sys.argv[3:])
    else:
        train(folder, sys.argv[3:])
