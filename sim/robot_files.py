"""Reading a user's robot file (URDF or MJCF) into MJCF text that MuJoCo compiles on any machine.

Why its own module: robot files come from CAD exporters and ROS packages, and name their meshes relative to
the file, relative to the MJCF ``meshdir``, or as ``package://NAME/...`` URIs that ROS resolves against the
folder holding the package ``NAME``. MuJoCo resolves none of the package URIs and resolves relative paths
against the working directory when it compiles text, so every asset path is made absolute here, once, and a
missing mesh fails with one line naming it and the folders searched. MuJoCo reads only binary STL: an ASCII STL
is handed to it as its binary copy (``sim.stl``), and a corrupt STL fails with one line naming it.

A URDF is compiled by MuJoCo 4.0.1 itself (its URDF importer): the ``<mujoco><compiler .../></mujoco>``
extension is written into it with ``discardvisual="false"`` (visual meshes render, collision meshes collide),
``fusestatic="false"`` (fixed-joint links stay bodies, so links keep their names) and ``strippath="false"``
(the absolute paths written here are kept). Both formats are then edited further as one ``MjSpec``
(``sim.robot``); the text is not round-tripped through ``MjSpec.to_xml``, which rounds numbers to 6 digits.

Example:
    >>> spec = mujoco.MjSpec.from_string(robot_file_text("arm.urdf", package_dirs=["~/ws/src"]))  # doctest: +SKIP
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import mujoco

from sim.stl import loadable_stl

ROBOT_SUFFIXES = (".urdf", ".xml")
# MJCF elements whose ``file`` attribute names an asset, and the compiler attribute of their folder.
_ASSET_DIRS = {"mesh": "meshdir", "hfield": "assetdir", "texture": "texturedir", "skin": "assetdir"}


def _package_roots(file_dir: Path, package_dirs: Sequence[str | os.PathLike]) -> list[Path]:
    """Where ``package://NAME`` may live: the given folders (and ROS_PACKAGE_PATH), then every folder above
    the robot file (a package folder is found as a child of one of them, or as one of them itself)."""
    roots = [Path(p).expanduser().resolve() for p in package_dirs]
    roots += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    roots += [file_dir, *file_dir.parents]
    return roots


def resolve_asset_path(
    uri: str, file_dir: Path, package_dirs: Sequence[str | os.PathLike] = (), base_dir: Path | None = None
) -> Path:
    """The absolute path of an asset named in a robot file.

    Args:
        uri: ``package://NAME/rel/path``, ``file:///abs/path``, an absolute path or a path relative to
            ``base_dir`` (default: the robot file's folder ``file_dir``).
        package_dirs: extra folders holding ROS packages (searched first).
    Raises:
        FileNotFoundError: one line naming the asset and where it was looked for.
    """
    if uri.startswith("file://"):
        uri = uri[len("file://") :]
    if uri.startswith("package://"):
        name, _, rel = uri[len("package://") :].partition("/")
        tried = []
        for root in _package_roots(file_dir, package_dirs):
            for pkg in (root / name, root) if root.name == name else (root / name,):
                cand = pkg / rel
                if cand.is_file():
                    return cand.resolve()
                tried.append(str(pkg))
        shown = ", ".join(dict.fromkeys(tried[:6]))
        raise FileNotFoundError(
            f"robot mesh {uri!r} not found: no package folder {name!r} holding {rel!r} in {shown} ... "
            f"(add the folder that holds {name}/ to data.package_dirs)"
        )
    path = Path(uri).expanduser()
    if not path.is_absolute():
        path = (base_dir or file_dir) / path
    if not path.is_file():
        raise FileNotFoundError(f"robot mesh {uri!r} not found (looked for {path})")
    return path.resolve()


def mesh_path(
    uri: str, file_dir: Path, package_dirs: Sequence[str | os.PathLike] = (), base_dir: Path | None = None
) -> Path:
    """:func:`resolve_asset_path` for a mesh, and an STL made loadable: an ASCII STL is replaced by its binary
    copy (``sim.stl``; MuJoCo reads only binary STL). ValueError naming the file for a corrupt STL."""
    path = resolve_asset_path(uri, file_dir, package_dirs, base_dir)
    return loadable_stl(path) if path.suffix.lower() == ".stl" else path


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as err:
        raise ValueError(f"data.robot={path} is not valid XML ({err})") from None


def _urdf_text(path: Path, package_dirs: Sequence[str | os.PathLike]) -> str:
    root = _parse(path)
    if root.tag != "robot":
        raise ValueError(f"data.robot={path} is not a URDF (its root element is <{root.tag}>, not <robot>)")
    for mesh in root.iter("mesh"):
        if mesh.get("filename"):
            mesh.set("filename", str(mesh_path(mesh.get("filename"), path.parent, package_dirs)))
    for ext in root.findall("mujoco"):
        root.remove(ext)
    ext = ET.Element("mujoco")
    ET.SubElement(
        ext,
        "compiler",
        {"discardvisual": "false", "fusestatic": "false", "strippath": "false", "balanceinertia": "true"},
    )
    root.insert(0, ext)
    return ET.tostring(root, encoding="unicode")


def _inline_includes(root: ET.Element, file_dir: Path) -> None:
    for parent in list(root.iter()):
        for k, child in enumerate(list(parent)):
            if child.tag != "include":
                continue
            inc_path = resolve_asset_path(child.get("file", ""), file_dir)
            inc = _parse(inc_path)
            _inline_includes(inc, inc_path.parent)
            parent.remove(child)
            for j, sub in enumerate(list(inc) if inc.tag == "mujocoinclude" else [inc]):
                parent.insert(k + j, sub)


def _mjcf_text(path: Path, package_dirs: Sequence[str | os.PathLike]) -> str:
    root = _parse(path)
    if root.tag != "mujoco":
        raise ValueError(f"data.robot={path} is not an MJCF file (its root element is <{root.tag}>, not <mujoco>)")
    _inline_includes(root, path.parent)
    compiler = root.find("compiler")
    dirs = {}
    for key in ("meshdir", "texturedir", "assetdir"):
        value = compiler.get(key) if compiler is not None else None
        dirs[key] = (path.parent / value) if value else None
    base_all = dirs["assetdir"] or path.parent
    for tag, key in _ASSET_DIRS.items():
        for el in root.iter(tag):
            if el.get("file"):
                base = dirs.get(key) or base_all
                find = mesh_path if tag == "mesh" else resolve_asset_path
                if tag == "mesh" and not el.get("name"):  # MuJoCo names it after its file: keep that name
                    el.set("name", Path(el.get("file")).stem)
                el.set("file", str(find(el.get("file"), path.parent, package_dirs, base_dir=base)))
    if compiler is not None:
        for key in ("meshdir", "texturedir", "assetdir"):
            compiler.attrib.pop(key, None)
    return ET.tostring(root, encoding="unicode")


def robot_file_text(path: str | os.PathLike, package_dirs: Sequence[str | os.PathLike] = ()) -> str:
    """The text of a URDF (``.urdf``) or MJCF (``.xml``) robot file that MuJoCo compiles from anywhere: every
    asset path absolute, includes inlined, the URDF compiler extension written; checked by compiling it.

    Raises:
        FileNotFoundError: the file or one of its meshes is missing (one line naming it).
        ValueError: not a URDF/MJCF, or MuJoCo cannot compile it (its message, with the file's name).
    """
    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f"data.robot={path}: no such file (a .urdf or MJCF .xml robot file)")
    if p.suffix.lower() not in ROBOT_SUFFIXES:
        raise ValueError(f"data.robot={path}: unknown robot file type {p.suffix!r}; allowed: .urdf, .xml (MJCF)")
    p = p.resolve()
    text = _urdf_text(p, package_dirs) if p.suffix.lower() == ".urdf" else _mjcf_text(p, package_dirs)
    try:
        spec = mujoco.MjSpec.from_string(text)
        spec.compile()
    except (ValueError, mujoco.FatalError) as err:
        msg = " ".join(str(err).split())
        raise ValueError(f"data.robot={path}: MuJoCo cannot compile it: {msg}") from None
    return text
