"""One station with one part in MuJoCo: kinematic belt and fence, a free part.

:class:`TwinWorld` owns a ``mujoco.MjModel`` / ``MjData`` pair built by
:func:`drivers.twin.mjcf.build_mjcf` and advances it in fixed 1 ms steps. The
belt and the fence are driven kinematically (their joint positions and
velocities are set before every step, as a stiff servo would hold them); only the
part is free. Everything in the API is in mm, degrees and simulated seconds.

Not thread-safe by itself; :class:`drivers.twin.plant.TwinPlant` adds the lock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.twin.errors import TwinUnavailable
from drivers.twin.mjcf import SUPPORT_RADIUS_MM, PartBody, build_mjcf, part_body
from drivers.twin.station import TwinStation
from drivers.world import Stop, belt_edge_crossed
from planning.part import Part

try:
    import mujoco
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise TwinUnavailable(
        "the physics twin needs MuJoCo: pip install 'celld[twin]' (mujoco==4.0.1)"
    ) from exc

__all__ = ["FenceProfile", "Pose", "TraceSample", "TwinWorld"]

_MM = 1e-3
_BELT_WRAP_M = 0.5  # wrap the belt slide back once it ran this far
#: Slip speed below which belt friction turns viscous (regularised Coulomb law).
#: Explicit forces stay stable for eps > mu g dt / 2 (1.5 mm/s at mu 0.3, 1 ms).
FRICTION_EPS_MM_S = 2.0


@dataclass(frozen=True, slots=True)
class Pose:
    """A part pose: a part point p is at R(theta)(p - com) + (x, y).

    ``theta_deg`` is unwrapped (continuous over a run); use ``theta_mod_deg`` for
    the orientation in [0, 360).
    """

    theta_deg: float
    x_mm: float
    y_mm: float

    @property
    def theta_mod_deg(self) -> float:
        return self.theta_deg % 360.0


@dataclass(frozen=True, slots=True)
class TraceSample:
    """One sample of a run, for recordings: time, fence angle and origin, part pose."""

    time_s: float
    fence_deg: float
    fence_x_mm: float
    fence_y_mm: float
    theta_deg: float
    x_mm: float
    y_mm: float
    part_present: bool


@dataclass(frozen=True, slots=True)
class FenceProfile:
    """A trapezoidal (or triangular) move of the fence angle from ``t0_s``."""

    start_deg: float
    target_deg: float
    speed_dps: float
    accel_dps2: float
    t0_s: float

    @property
    def duration_s(self) -> float:
        d = abs(self.target_deg - self.start_deg)
        v, a = self.speed_dps, self.accel_dps2
        if d * a <= v * v:  # triangular: never reaches full speed
            return 2.0 * math.sqrt(d / a)
        return d / v + v / a

    def at(self, t_s: float) -> tuple[float, float]:
        """Angle (deg) and angular velocity (deg/s) at simulated time ``t_s``."""
        d = self.target_deg - self.start_deg
        sign = 1.0 if d >= 0 else -1.0
        dist = abs(d)
        v, a = self.speed_dps, self.accel_dps2
        tau = t_s - self.t0_s
        if tau <= 0 or dist == 0:
            return self.start_deg, 0.0
        if dist * a <= v * v:
            vpk = math.sqrt(dist * a)
            t_acc, t_flat = vpk / a, 0.0
        else:
            vpk = v
            t_acc, t_flat = v / a, dist / v - v / a
        total = 2 * t_acc + t_flat
        if tau >= total:
            return self.target_deg, 0.0
        if tau < t_acc:
            s, w = 0.5 * a * tau * tau, a * tau
        elif tau < t_acc + t_flat:
            s, w = 0.5 * a * t_acc * t_acc + vpk * (tau - t_acc), vpk
        else:
            r = total - tau
            s, w = dist - 0.5 * a * r * r, a * r
        return self.start_deg + sign * s, sign * w


class TwinWorld:
    """The station and one part, stepped in MuJoCo.

    Parameters
    ----------
    part : Part
    station : TwinStation
    seed : int, keyword-only
        Seeds the per-support friction spread (``station.friction_spread``); the
        simulation itself is deterministic.
    """

    def __init__(self, part: Part, station: TwinStation, *, seed: int = 0) -> None:
        self.part = part
        self.station = station
        self.body: PartBody = part_body(part, station)
        self.xml = build_mjcf(part, station)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model

        def qadr(name: str) -> int:
            return int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])

        def vadr(name: str) -> int:
            return int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])

        self._q_belt, self._v_belt = qadr("belt_slide"), vadr("belt_slide")
        self._q_fence = (qadr("fence_x"), qadr("fence_y"), qadr("fence_hinge"))
        self._v_fence = (vadr("fence_x"), vadr("fence_y"), vadr("fence_hinge"))
        self._q_part = (qadr("part_x"), qadr("part_y"), qadr("part_z"), qadr("part_yaw"))
        self._v_part = (vadr("part_x"), vadr("part_y"), vadr("part_z"), vadr("part_yaw"))
        self._part_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "part")
        sup = self.body.supports_mm * _MM
        self._sup_x, self._sup_y = sup[:, 0].copy(), sup[:, 1].copy()
        g = abs(float(m.opt.gravity[2]))
        mu = np.full(len(sup), station.belt_friction)
        if station.friction_spread > 0:
            rng = np.random.default_rng(seed)
            mu = mu * np.clip(1.0 + station.friction_spread * rng.standard_normal(len(sup)),
                              0.05, None)
        self._mu_n_each = mu * self.body.mass_kg * g / len(sup)
        self._eps2 = (FRICTION_EPS_MM_S * _MM) ** 2
        self.belt_running = True
        self.belt_set_mm_s = station.belt_speed_mm_s
        self._profile = FenceProfile(0.0, 0.0, 1.0, 1.0, 0.0)
        self.part_present = False
        #: Sample the state every this many simulated seconds into ``trace`` (0: off).
        self.trace_every_s = 0.0
        self.trace: list[TraceSample] = []
        self._next_trace_s = 0.0
        self._apply_kinematics()
        mujoco.mj_forward(self.model, self.data)
        self.remove_part()

    # ----------------------------------------------------------------- time
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def dt_s(self) -> float:
        return float(self.model.opt.timestep)

    # ----------------------------------------------------------------- belt
    def set_belt(self, running: bool, speed_mm_s: float | None = None) -> None:
        """Start or stop the belt; ``speed_mm_s`` (> 0) changes the set speed."""
        if speed_mm_s is not None:
            if not (math.isfinite(speed_mm_s) and speed_mm_s > 0):
                raise ValueError(f"speed_mm_s: expected a finite number > 0, got {speed_mm_s!r}")
            self.belt_set_mm_s = float(speed_mm_s)
        self.belt_running = bool(running)

    def belt_speed_mm_s(self) -> float:
        return self.belt_set_mm_s if self.belt_running else 0.0

    # ---------------------------------------------------------------- fence
    def fence_angle_deg(self) -> float:
        return self._profile.at(self.time_s)[0]

    def fence_moving(self) -> bool:
        return self.time_s < self._profile.t0_s + self._profile.duration_s

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        """Start a trapezoidal move from the current angle to ``target_deg``."""
        if not (math.isfinite(target_deg) and -185.0 <= target_deg <= 185.0):
            raise ValueError(
                f"target_deg: expected a finite angle in [-185, 185], got {target_deg!r}"
            )
        if not (math.isfinite(velocity_dps) and velocity_dps > 0):
            raise ValueError(f"velocity_dps: expected a finite number > 0, got {velocity_dps!r}")
        now = self.time_s
        angle, _ = self._profile.at(now)
        # A new command while moving restarts from the current angle at rest (a servo's
        # profile generator would blend; the daemon never re-targets a moving axis).
        self._profile = FenceProfile(angle, float(target_deg), float(velocity_dps),
                                     self.station.accel_dps2, now)

    def halt_fence(self) -> None:
        """Quick stop: hold the current angle from now on (the drive's deceleration
        ramp, a few tens of milliseconds, is not modelled)."""
        now = self.time_s
        angle, _ = self._profile.at(now)
        self._profile = FenceProfile(angle, angle, 1.0, self.station.accel_dps2, now)

    def follow(self, other: TwinWorld) -> None:
        """Take over ``other``'s time, fence motion and belt (switching part types)."""
        self.data.time = other.data.time
        self._profile = other._profile
        self.set_belt(other.belt_running, other.belt_set_mm_s)
        self.trace.clear()
        self._apply_kinematics()

    def fence_origin_mm(self, angle_deg: float) -> tuple[float, float]:
        """Where the fence frame's origin (the pivot point) is at ``angle_deg``.

        For the fixed pivot this is ``pivot_mm``. With the rolling pivot circle of
        §4.1 (radius r) the fence rolls without slipping on a circle tangent to its
        face at the pivot point: after a CCW (CW) turn by 180 degrees the fence
        has moved 2r up the belt and pi r to the right (left).
        """
        px, py = self.station.pivot_mm
        r = self.station.pivot_radius_mm
        if r == 0.0:
            return px, py
        phi = math.radians(angle_deg)
        ox = px + r * math.sin(phi) - r * phi * math.cos(phi)
        oy = py + r - r * math.cos(phi) - r * phi * math.sin(phi)
        return ox, oy

    def to_fence_frame(self, points_mm: NDArray[np.float64]) -> NDArray[np.float64]:
        """World points (mm) in the fence frame: x along the face from the pivot (the
        stops at ``left_mm`` and ``right_mm``), y out of the face (the part's side)."""
        ang = self.fence_angle_deg()
        ox, oy = self.fence_origin_mm(ang)
        c, s = math.cos(math.radians(ang)), math.sin(math.radians(ang))
        d = np.asarray(points_mm, dtype=np.float64) - (ox, oy)
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])

    # ----------------------------------------------------------------- part
    def place_part(self, theta_deg: float, x_mm: float, y_mm: float) -> None:
        """Put the part at a pose, at rest on the belt (moving with it)."""
        q, v = self._q_part, self._v_part
        d = self.data
        d.qpos[q[0]], d.qpos[q[1]] = x_mm * _MM, y_mm * _MM
        d.qpos[q[2]] = 0.0
        d.qpos[q[3]] = math.radians(theta_deg)
        d.qvel[v[0]], d.qvel[v[2]], d.qvel[v[3]] = 0.0, 0.0, 0.0
        d.qvel[v[1]] = -self.belt_speed_mm_s() * _MM
        self.part_present = True
        mujoco.mj_forward(self.model, d)

    def drop_part(self, theta_deg: float, x_mm: float, *, gap_mm: float = 2.0) -> None:
        """Place the part at orientation ``theta_deg`` with its lowest hull point
        ``gap_mm`` above the fence line at angle 0 (y = ``pivot_mm[1]``) and its centre of
        mass at ``x_mm`` (station frame)."""
        c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
        low = float(np.min(s * self.body.hull_mm[:, 0] + c * self.body.hull_mm[:, 1]))
        self.place_part(theta_deg, x_mm, self.station.pivot_mm[1] + gap_mm - low)

    def remove_part(self) -> None:
        """Take the part off the belt (parked far away, out of every contact)."""
        q, v = self._q_part, self._v_part
        self.data.qpos[q[0]], self.data.qpos[q[1]] = 10.0, 10.0
        self.data.qpos[q[2]] = 1.0
        for i in v:
            self.data.qvel[i] = 0.0
        self.part_present = False
        mujoco.mj_forward(self.model, self.data)

    def part_pose(self) -> Pose:
        q = self._q_part
        d = self.data
        return Pose(math.degrees(float(d.qpos[q[3]])), float(d.qpos[q[0]]) / _MM,
                    float(d.qpos[q[1]]) / _MM)

    def part_hull_world_mm(self) -> NDArray[np.float64]:
        """Hull vertices in the world, shape (m, 2), mm."""
        p = self.part_pose()
        c, s = math.cos(math.radians(p.theta_deg)), math.sin(math.radians(p.theta_deg))
        h = self.body.hull_mm
        return np.column_stack(
            [c * h[:, 0] - s * h[:, 1] + p.x_mm, s * h[:, 0] + c * h[:, 1] + p.y_mm]
        )

    def part_in_fence_frame(self) -> NDArray[np.float64]:
        """Hull vertices in the fence-face frame, shape (m, 2), mm."""
        return self.to_fence_frame(self.part_hull_world_mm())

    def relative_theta_deg(self) -> float:
        """Part orientation relative to the fence (unwrapped), degrees."""
        return self.part_pose().theta_deg - self.fence_angle_deg()

    def part_height_mm(self) -> float:
        """Height of the part's top above the fence face (the curtain's diameter)."""
        return float(np.max(self.part_in_fence_frame()[:, 1]))

    def part_clearance_mm(self) -> float:
        """Gap between the part's lowest hull point and the fence face."""
        return float(np.min(self.part_in_fence_frame()[:, 1]))

    def part_on_belt(self) -> bool:
        """False once the part has fallen off: tipped or flown off (its supports left the
        belt's top), or its centre of mass beyond a belt edge (the one rule of
        :func:`drivers.world.belt_edge_crossed`)."""
        return self.part_present and self.off_belt_edge() is None and not self.fallen()

    def fallen(self) -> bool:
        """The part has left the belt's top (tipped or flown off)."""
        z = float(self.data.qpos[self._q_part[2]]) / _MM
        return abs(z) >= 5 * SUPPORT_RADIUS_MM

    def off_belt_edge(self) -> Stop | None:
        """The belt edge the part's centre of mass is beyond, if any."""
        return belt_edge_crossed(self.part_pose().x_mm, self.station.belt.width_mm)

    # ----------------------------------------------------------------- step
    def _apply_kinematics(self) -> None:
        d = self.data
        v_belt = -self.belt_speed_mm_s() * _MM
        if abs(d.qpos[self._q_belt]) > _BELT_WRAP_M:
            d.qpos[self._q_belt] = 0.0
        d.qvel[self._v_belt] = v_belt
        t = float(d.time)
        ang, w = self._profile.at(t)
        ox, oy = self.fence_origin_mm(ang)
        px, py = self.station.pivot_mm
        qx, qy, qh = self._q_fence
        vx, vy, vh = self._v_fence
        d.qpos[qx], d.qpos[qy], d.qpos[qh] = (ox - px) * _MM, (oy - py) * _MM, math.radians(ang)
        d.qvel[vh] = math.radians(w)
        r = self.station.pivot_radius_mm
        if r:
            phi, wr = math.radians(ang), math.radians(w)
            d.qvel[vx] = r * phi * math.sin(phi) * wr * _MM
            d.qvel[vy] = -r * phi * math.cos(phi) * wr * _MM
        else:
            d.qvel[vx] = d.qvel[vy] = 0.0

    def _apply_belt_friction(self) -> None:
        """Coulomb friction of the belt on every support, as one wrench at the com."""
        d = self.data
        if not self.part_present:
            d.xfrc_applied[self._part_body] = 0.0
            return
        q, v = self._q_part, self._v_part
        yaw = float(d.qpos[q[3]])
        c, s = math.cos(yaw), math.sin(yaw)
        sx, sy = self._sup_x, self._sup_y
        rx, ry = c * sx - s * sy, s * sx + c * sy
        w = float(d.qvel[v[3]])
        ux = float(d.qvel[v[0]]) - w * ry
        uy = float(d.qvel[v[1]]) + w * rx + self.belt_speed_mm_s() * _MM
        scale = -self._mu_n_each / np.sqrt(ux * ux + uy * uy + self._eps2)
        fx, fy = scale * ux, scale * uy
        # Only while the part stands on the belt (its supports carry its weight).
        z = float(d.qpos[q[2]])
        on = 1.0 if z < 0.5 * SUPPORT_RADIUS_MM * _MM else 0.0
        d.xfrc_applied[self._part_body, 0] = on * float(fx.sum())
        d.xfrc_applied[self._part_body, 1] = on * float(fy.sum())
        d.xfrc_applied[self._part_body, 5] = on * float((rx * fy - ry * fx).sum())

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps."""
        m, d = self.model, self.data
        for _ in range(n):
            self._apply_kinematics()
            self._apply_belt_friction()
            mujoco.mj_step(m, d)
        self._apply_kinematics()
        if self.trace_every_s and d.time >= self._next_trace_s:
            self._next_trace_s = d.time + self.trace_every_s
            p = self.part_pose()
            ang = self.fence_angle_deg()
            self.trace.append(TraceSample(float(d.time), ang, *self.fence_origin_mm(ang),
                                          p.theta_deg, p.x_mm, p.y_mm, self.part_present))

    def reset(self) -> None:
        """Back to time 0: fence at 0, belt running at the set speed, no part, no trace."""
        mujoco.mj_resetData(self.model, self.data)
        self._profile = FenceProfile(0.0, 0.0, 1.0, 1.0, 0.0)
        self.trace.clear()
        self._next_trace_s = 0.0
        self._apply_kinematics()
        self.remove_part()

    def advance(self, seconds: float) -> None:
        """Advance by ``seconds`` of simulated time (rounded to whole steps)."""
        self.step(max(0, round(seconds / self.dt_s)))
