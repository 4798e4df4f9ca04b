"""Build the MuJoCo model (MJCF text) of one station with one part.

World (mm in the API, metres inside MuJoCo): the station frame of
:mod:`planning.mechanics.station`: x across the belt, the belt's centre line x = 0, the
belt top z = 0, parts driven toward -y; the fence turns about ``[fence].pivot_mm`` and
at angle 0 its face is the line through the pivot along +x, from the left stop at
``pivot + left_mm`` to the right stop at ``pivot + right_mm``.

Bodies and why they look the way they do (measured on MuJoCo 4.0.1, see issue 7):

* ``belt``: a heavy box on a slide joint along y. Its ``qvel`` is set to the belt
  velocity before every step (a plane cannot move), and its ``qpos`` is wrapped
  back when it has run far, which a flat box does not notice.
* ``fence``: a body on joints ``fence_x``, ``fence_y`` (slides, used only by the
  rolling pivot circle of §4.1) and the hinge ``fence_hinge`` about z, driven
  kinematically like the belt (position and velocity set every step from the
  motion profile). It carries the fence plate and one stop at each end. The
  fence geoms have ``priority="1"`` so their friction (0: the frictionless fence
  of ch. 4, ``condim="1"``) wins over the part's.
* ``part``: its frame is the centre of mass, its joints slide x, y, z and hinge z
  (the yaw is the thesis's theta directly). It touches the belt only through a grid
  of small support spheres on its real footprint (nonconvex parts included), all at
  one height and unable to tip, so the support pressure is uniform and the centre
  of friction is the centre of mass; it touches the fence and stops only through
  a convex mesh of its hull prism (contact never needs more than the hull).
  Explicit inertial at the centre of mass.
* ``cone="elliptic"`` (pyramidal cones let the part creep along the fence),
  1 ms steps, ``implicitfast``, ``solref`` time constant two steps,
  ``<compiler angle="radian"/>``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.twin.station import TwinStation
from planning.mechanics.support import support_grid
from planning.part import Part

__all__ = ["PartBody", "build_mjcf", "part_body"]

_MM = 1e-3  # metres per mm
SUPPORT_RADIUS_MM = 1.0
FENCE_THICKNESS_MM = 6.0
FENCE_HEIGHT_MM = 30.0
STOP_THICKNESS_MM = 4.0
BELT_LENGTH_MM = 3000.0  # along y; qpos is wrapped well before an end comes near


@dataclass(frozen=True, slots=True)
class PartBody:
    """The part as the twin builds it, in the part's centre-of-mass frame (mm).

    Attributes
    ----------
    hull_mm : ndarray, shape (m, 2)
        Convex-hull vertices relative to the centre of mass, counter-clockwise.
    supports_mm : ndarray, shape (k, 2)
        Support-sphere centres relative to the centre of mass; their mean is 0.
    mass_kg : float
    izz_kg_m2 : float
        Moment of inertia about the vertical axis through the centre of mass.
    """

    hull_mm: NDArray[np.float64]
    supports_mm: NDArray[np.float64]
    mass_kg: float
    izz_kg_m2: float


def _polygon_izz_about(v: NDArray[np.float64], c: NDArray[np.float64]) -> tuple[float, float]:
    """Area (mm^2) and polar second moment about point c (mm^4) of a simple polygon."""
    p = v - c
    x0, y0 = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = x0 * y1 - x1 * y0
    area = cross.sum() / 2.0
    jxx = (cross * (y0 * y0 + y0 * y1 + y1 * y1)).sum() / 12.0
    jyy = (cross * (x0 * x0 + x0 * x1 + x1 * x1)).sum() / 12.0
    sign = 1.0 if area >= 0 else -1.0
    return abs(float(area)), float(sign * (jxx + jyy))


def part_body(part: Part, station: TwinStation) -> PartBody:
    """Geometry, mass and inertia of the part as the twin builds it."""
    area_mm2, j_mm4 = _polygon_izz_about(part.vertices, part.com)
    t_mm = station.part_thickness_mm
    rho = station.part_density_kg_m3
    mass = rho * area_mm2 * t_mm * _MM**3
    izz = rho * j_mm4 * t_mm * _MM**5
    return PartBody(
        hull_mm=np.asarray(part.hull_points - part.com, dtype=np.float64),
        supports_mm=support_grid(part, station.supports, inset_mm=SUPPORT_RADIUS_MM),
        mass_kg=float(mass),
        izz_kg_m2=float(izz),
    )


def _f(x: float) -> str:
    return f"{x:.9g}"


def build_mjcf(part: Part, station: TwinStation) -> str:
    """The MJCF text of the station with ``part``.

    The part starts at the origin; :class:`drivers.twin.world.TwinWorld` places it.
    Geometry in the XML is in metres.
    """
    body = part_body(part, station)
    px, py = station.pivot_mm
    left, right = station.left_mm, station.right_mm
    t = station.part_thickness_mm
    ts = station.timestep_s
    solref = f'solref="{_f(2 * ts)} 1"'

    # Fence frame origin = pivot, the face through it along +x; geometry relative to it.
    fx0, fy0 = 0.5 * (left + right), 0.0  # fence-face middle relative to the pivot
    fence_friction = station.fence_friction
    if fence_friction > 0:
        fence_contact = f'condim="3" friction="{_f(fence_friction)} 0 0"'
    else:
        fence_contact = 'condim="1" friction="0 0 0"'
    fence_geom_attrs = f'priority="1" {fence_contact} contype="2" conaffinity="0" {solref}'
    plate_len = station.fence_length_mm + 2 * STOP_THICKNESS_MM
    stop_h = station.stop_height_mm
    fz = FENCE_HEIGHT_MM / 2

    prism = []
    z0, z1 = 0.5 * SUPPORT_RADIUS_MM, t
    for zz in (z0, z1):
        for x, y in body.hull_mm:
            prism.append(f"{_f(x * _MM)} {_f(y * _MM)} {_f(zz * _MM)}")
    spheres = "\n".join(
        f'        <geom name="support{k}" type="sphere" size="{_f(SUPPORT_RADIUS_MM * _MM)}" '
        f'pos="{_f(x * _MM)} {_f(y * _MM)} {_f(SUPPORT_RADIUS_MM * _MM)}" class="support"/>'
        for k, (x, y) in enumerate(body.supports_mm)
    )
    belt_half = (station.belt_width_mm / 2, BELT_LENGTH_MM / 2, 5.0)
    sup_mass = body.mass_kg  # geoms carry no mass: the inertial element says it all
    izz = body.izz_kg_m2
    inertia = f"{_f(0.6 * izz)} {_f(0.6 * izz)} {_f(izz)}"  # x, y unused: no tipping joints

    def stop_pos(side: int) -> str:
        x = (right if side > 0 else left) + side * STOP_THICKNESS_MM / 2
        return f"{_f(x * _MM)} {_f((fy0 + stop_h / 2) * _MM)} {_f(fz * _MM)}"

    stop_size = f"{_f(STOP_THICKNESS_MM / 2 * _MM)} {_f(stop_h / 2 * _MM)} {_f(fz * _MM)}"

    return f"""<mujoco model="celld-twin-{_xml_name(part.name)}">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{_f(ts)}" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"/>
  <default>
    <default class="support">
      <geom contype="0" conaffinity="1" condim="1" friction="0 0 0"
            {solref} rgba="0.9 0.6 0.1 1"/>
    </default>
  </default>
  <asset>
    <mesh name="hull" vertex="{' '.join(prism)}"/>
  </asset>
  <worldbody>
    <light pos="0 0 1" dir="0 0 -1"/>
    <body name="belt" pos="0 0 {_f(-belt_half[2] * _MM)}">
      <joint name="belt_slide" type="slide" axis="0 1 0" armature="1000"/>
      <inertial pos="0 0 0" mass="1000" diaginertia="100 100 100"/>
      <geom name="belt" type="box" size="{' '.join(_f(s * _MM) for s in belt_half)}"
            contype="1" conaffinity="0" condim="1" friction="0 0 0"
            {solref} rgba="0.2 0.2 0.2 1"/>
    </body>
    <body name="fence" pos="{_f(px * _MM)} {_f(py * _MM)} 0">
      <joint name="fence_x" type="slide" axis="1 0 0" armature="1000"/>
      <joint name="fence_y" type="slide" axis="0 1 0" armature="1000"/>
      <joint name="fence_hinge" type="hinge" axis="0 0 1" armature="1000"/>
      <inertial pos="0 0 0" mass="100" diaginertia="10 10 10"/>
      <geom name="fence" type="box" {fence_geom_attrs} rgba="0.6 0.8 1 0.8"
            pos="{_f(fx0 * _MM)} {_f((fy0 - FENCE_THICKNESS_MM / 2) * _MM)} {_f(fz * _MM)}"
            size="{_f(plate_len / 2 * _MM)} {_f(FENCE_THICKNESS_MM / 2 * _MM)} {_f(fz * _MM)}"/>
      <geom name="stop_right" type="box" {fence_geom_attrs} rgba="1 0.3 0.3 1"
            pos="{stop_pos(+1)}" size="{stop_size}"/>
      <geom name="stop_left" type="box" {fence_geom_attrs} rgba="1 0.3 0.3 1"
            pos="{stop_pos(-1)}" size="{stop_size}"/>
    </body>
    <body name="part" pos="0 0 0">
      <joint name="part_x" type="slide" axis="1 0 0"/>
      <joint name="part_y" type="slide" axis="0 1 0"/>
      <joint name="part_z" type="slide" axis="0 0 1"/>
      <joint name="part_yaw" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{_f(sup_mass)}" diaginertia="{inertia}"/>
      <geom name="hull" type="mesh" mesh="hull" contype="0" conaffinity="2" condim="1"
            {solref} rgba="0.9 0.9 0.3 0.6"/>
{spheres}
    </body>
  </worldbody>
  <contact>
    <exclude body1="belt" body2="fence"/>
  </contact>
</mujoco>
"""


def _xml_name(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
