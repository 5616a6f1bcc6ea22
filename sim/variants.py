"""Damage variants of the arm, made by editing the one MJCF source (``sim/arm.xml``) as an XML tree.

- ``intact``: the arm as designed.
- ``short_link``: link2 shortened by 40 % (0.10 m -> 0.06 m); the end-effector follows it down.
- ``bent_link``: the end-effector bent by 30 degrees about its pitch axis at half its length.
- ``no_end_effector``: the end-effector link is gone; its joint stays (q keeps 4 entries and joint3 moves
  nothing), and ``ee_tip`` sits on joint3's axis at the top of link2, the new tip of the chain.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco

ARM_XML = Path(__file__).with_name("arm.xml")
VARIANTS: tuple[str, ...] = ("intact", "short_link", "bent_link", "no_end_effector")

SHORT_LINK_FACTOR = 0.6
BEND_ANGLE_RAD = math.radians(30.0)


def _fmt(*values: float) -> str:
    return " ".join(f"{v:.10g}" for v in values)


def _vec(text: str | None, default: tuple[float, ...]) -> list[float]:
    return [float(v) for v in text.split()] if text else list(default)


def _named(root: ET.Element, tag: str, name: str) -> ET.Element:
    found = root.find(f".//{tag}[@name='{name}']")
    if found is None:
        raise ValueError(f"{ARM_XML} has no <{tag} name='{name}'>; sim/variants.py relies on it")
    return found


def _link_cross_section(root: ET.Element) -> tuple[float, float]:
    geom = root.find(".//default[@class='link']/geom")
    if geom is None or geom.get("size") is None:
        raise ValueError(f"{ARM_XML} lacks <default class='link'><geom size=...>; sim/variants.py needs it")
    sx, sy, _ = _vec(geom.get("size"), ())
    return sx, sy


def _shorten_link2(root: ET.Element) -> None:
    sx, sy = _link_cross_section(root)
    child = _named(root, "body", "end_effector")
    length = _vec(child.get("pos"), (0.0, 0.0, 0.0))[2]
    new = length * SHORT_LINK_FACTOR
    geom = _named(root, "geom", "link2_geom")
    geom.set("size", _fmt(sx, sy, new / 2))
    geom.set("pos", _fmt(0.0, 0.0, new / 2))
    _named(root, "geom", "link2_servo").set("pos", _fmt(0.0, 0.0, new))
    child.set("pos", _fmt(0.0, 0.0, new))


def _bend_end_effector(root: ET.Element) -> None:
    body = _named(root, "body", "end_effector")
    geom = _named(root, "geom", "ee_geom")
    sx, sy, half = _vec(geom.get("size"), ())
    length = 2 * half
    # Proximal half stays on the joint axis; the distal half turns by the bend angle about y at the midpoint.
    geom.set("size", _fmt(sx, sy, half / 2))
    geom.set("pos", _fmt(0.0, 0.0, half / 2))
    s, c = math.sin(BEND_ANGLE_RAD), math.cos(BEND_ANGLE_RAD)
    mid = length / 2
    distal = ET.Element(
        "geom",
        {
            "name": "ee_distal_geom",
            "class": geom.get("class", "link"),
            "size": _fmt(sx, sy, half / 2),
            "pos": _fmt(s * half / 2, 0.0, mid + c * half / 2),
            "euler": _fmt(0.0, BEND_ANGLE_RAD, 0.0),
        },
    )
    body.insert(list(body).index(geom) + 1, distal)
    _named(root, "site", "ee_tip").set("pos", _fmt(s * mid, 0.0, mid + c * mid))


def _remove_end_effector(root: ET.Element) -> None:
    body = _named(root, "body", "end_effector")
    body.remove(_named(root, "geom", "ee_geom"))
    _named(root, "site", "ee_tip").set("pos", _fmt(0.0, 0.0, 0.0))
    # A body needs mass for MuJoCo to accept its joint; a massless inertial keeps it out of every render.
    body.insert(0, ET.Element("inertial", {"pos": "0 0 0", "mass": "1e-6", "diaginertia": "1e-9 1e-9 1e-9"}))


_EDITS = {
    "intact": lambda root: None,
    "short_link": _shorten_link2,
    "bent_link": _bend_end_effector,
    "no_end_effector": _remove_end_effector,
}


def check_variant(variant: str) -> str:
    """Return ``variant`` if it is known, else raise ValueError listing the allowed names."""
    if variant not in _EDITS:
        raise ValueError(f"unknown arm variant {variant!r}; allowed: {', '.join(VARIANTS)}")
    return variant


def variant_xml(variant: str = "intact") -> str:
    """The MJCF text of one variant, edited from ``sim/arm.xml``."""
    check_variant(variant)
    tree = ET.parse(ARM_XML)
    root = tree.getroot()
    _EDITS[variant](root)
    if variant != "intact":
        root.set("model", f"{root.get('model', 'arm')}_{variant}")
    return ET.tostring(root, encoding="unicode")


def source_fingerprint() -> str:
    """A short hash of everything that decides what the simulator renders: arm.xml and every sim/*.py.

    Render caches keyed on it are invalidated by any change to the model, the variants or the renderer.
    """
    digest = hashlib.sha256()
    for path in [ARM_XML, *sorted(ARM_XML.parent.glob("*.py"))]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def load_model(variant: str = "intact") -> mujoco.MjModel:
    """Compile one variant into an ``MjModel``."""
    return mujoco.MjModel.from_xml_string(variant_xml(variant))
