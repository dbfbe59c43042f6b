"""The s-bot of the SWARM-BOTS project as MJCF, built from Python.

Baldassarre, Trianni, Bonani, Mondada, Dorigo & Nolfi 2006, "Self-organized
coordinated motion in groups of physically connected robots", IEEE TSMC-B, §II-A:
a cylindrical turret (diameter 11.6 cm) on a chassis through a motorized hinge;
the chassis a parallelepiped with four spherical wheels, the two lateral ones
motorized, the front and back ones passive; Coulomb friction 0.6; the turret can
optionally rotate only ±180° with respect to the chassis (the real robot's cables).

Body tree of one s-bot (the gripper links *turrets*, so the turret is the root)::

    turret{i}   cylinder; free joint, or none when welded into a rigid swarm-bot
      chassis{i}   box + 2 casters; hinge "turret{i}" (axis -z: its angle is the
                   turret's rotation relative to the chassis), site "traction{i}"
        wheel_left{i}, wheel_right{i}   spheres on hinges (axis +y: positive = forward)

Modelling choices (each one checked by tests/test_mjx_sbot.py):

- Only the two wheels and the two casters touch the floor (sphere-plane contacts);
  the chassis box and the turret cylinder never collide with the floor, so no
  cylinder-box or box-plane pair is ever generated (MJX lacks cylinder-box).
- The casters are frictionless spheres fixed to the chassis with ``priority="1"``
  and ``condim="1"``: with equal priority MuJoCo would take the floor's friction
  0.6 for their contacts too, and they would drag the robot ("passive wheels that
  rotate in any direction" cost no degrees of freedom this way).
- Wheel and turret motors are MuJoCo velocity servos (``kv``) with a torque limit,
  so that wheels slip when motion is blocked by linked s-bots, as in the paper.
  Their joints carry an armature (rotor inertia) so that the explicit servo is
  stable at dt = 10 ms even when a wheel spins free.
- The wheel radius follows from the paper's numbers: Table I's 156.96 cm is 0.85 of
  the theoretical maximum over 25 s at w_M = 3.375 rad/s, so
  r_w = 1.8466 m / (3.375 rad/s * 25 s) = 2.19 cm.
- The traction sensor is a MuJoCo ``force`` sensor on a site of the chassis body:
  ``cfrc_int`` of the chassis, the force its parent (the turret) exerts on it through
  the hinge, in the chassis frame (x front, y left). That is the paper's definition
  word for word ("the pulling force that the turret exerts on the chassis",
  "the horizontal components of the force acting on the hinge joint").

Collision bits (``contype``/``conaffinity``): bit 0 is the ground (floor against
wheels, casters, the passive object), bit 1 is body-body (turrets). Robot parts
never collide with each other unless the formation asks for it (semi-rigid links),
because contact slots grow with the square of the colliding geoms.
"""

from __future__ import annotations

import dataclasses

__all__ = ["SBotGeometry", "sbot_xml", "sbot_actuator_xml", "sbot_sensor_xml", "GROUND", "BODY"]

#: collision bit for floor contacts (wheels, casters, object)
GROUND = 1
#: collision bit for body-body contacts (turrets)
BODY = 2


@dataclasses.dataclass(frozen=True)
class SBotGeometry:
    """Physical constants of one simulated s-bot (SI units). Hashable structure."""

    turret_radius: float = 0.058  # diameter 11.6 cm (§II-A)
    turret_half_height: float = 0.015
    turret_mass: float = 0.25
    chassis_half_size: tuple = (0.045, 0.02, 0.012)  # parallelepiped between the wheels
    chassis_mass: float = 0.35
    wheel_radius: float = 0.0219  # r_w, from Table I (see module docstring)
    wheel_distance: float = 0.09  # d_w, between the two lateral wheels
    wheel_mass: float = 0.03
    caster_radius: float = 0.01
    caster_offset: float = 0.045  # front/back distance of the casters from the axle
    friction: float = 0.6  # Coulomb (§II-A)
    wheel_kv: float = 0.05  # N m s / rad: velocity servo gain
    wheel_torque: float = 0.05  # N m: torque limit (wheels slip when blocked)
    turret_kv: float = 0.05
    turret_torque: float = 0.1
    armature: float = 2e-3  # kg m^2, rotor inertia of each motorized joint
    rotation_limit: float | None = None  # degrees, e.g. 180 for the real s-bot

    @property
    def k(self) -> float:
        """Turret motor ratio k = r_w / d_w (§II-C): turret speed = k (w_l - w_r)."""
        return self.wheel_radius / self.wheel_distance

    @property
    def mass(self) -> float:
        return self.turret_mass + self.chassis_mass + 2 * self.wheel_mass + 0.01

    @property
    def turret_drop(self) -> float:
        """Height of the turret centre above the wheel axle (the chassis origin)."""
        return self.chassis_half_size[2] + self.turret_half_height + 0.002

    @property
    def turret_z(self) -> float:
        """Height of the turret centre above the floor."""
        return self.wheel_radius + self.turret_drop


def _f(x: float) -> str:
    return f"{x:.6g}"


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def sbot_xml(
    i: int,
    pos: tuple[float, float, float],
    geometry: SBotGeometry,
    *,
    free: bool,
    turret_contype: int = 0,
    turret_conaffinity: int = 0,
    joints: str = "",
    children: str = "",
) -> str:
    """MJCF ``<body name="turret{i}">`` of s-bot ``i`` at ``pos`` (turret centre, parent frame).

    ``free``: a free joint on the turret (a stand-alone s-bot); without it the turret
    is rigidly part of its parent body, or moves relative to it on ``joints`` (MJCF
    joint elements, e.g. the limited pivot of a semi-rigid link). ``children``: MJCF
    bodies nested in the turret (s-bots that hang from it). Every s-bot faces +x at
    ``qpos0``.
    """
    g = geometry
    hx, hy, hz = g.chassis_half_size
    r, rc = g.wheel_radius, g.caster_radius
    half_d = g.wheel_distance / 2
    limit = ""
    if g.rotation_limit is not None:
        limit = f' limited="true" range="{_v(-g.rotation_limit, g.rotation_limit)}"'
    joint = f'<freejoint name="root{i}"/>' if free else joints
    wheel = (
        f'type="sphere" size="{_f(r)}" mass="{_f(g.wheel_mass)}" friction="{_f(g.friction)} 0.005 0.0001" '
        f'condim="3" contype="0" conaffinity="{GROUND}"'
    )
    caster = (
        f'type="sphere" size="{_f(rc)}" mass="0.005" friction="0 0 0" priority="1" condim="1" '
        f'contype="0" conaffinity="{GROUND}"'
    )
    return f"""
    <body name="turret{i}" pos="{_v(*pos)}">
      {joint}
      <geom name="turret{i}" type="cylinder" size="{_v(g.turret_radius, g.turret_half_height)}" mass="{_f(g.turret_mass)}" friction="{_f(g.friction)} 0.005 0.0001" contype="{turret_contype}" conaffinity="{turret_conaffinity}" rgba="0.85 0.3 0.2 0.9"/>
      <body name="chassis{i}" pos="{_v(0, 0, -g.turret_drop)}">
        <joint name="turret{i}" type="hinge" axis="0 0 -1" armature="{_f(g.armature)}"{limit}/>
        <geom name="chassis{i}" type="box" size="{_v(hx, hy, hz)}" mass="{_f(g.chassis_mass)}" contype="0" conaffinity="0" rgba="0.3 0.3 0.35 1"/>
        <geom name="caster_front{i}" pos="{_v(g.caster_offset, 0, rc - r)}" {caster} rgba="0.15 0.15 0.15 1"/>
        <geom name="caster_back{i}" pos="{_v(-g.caster_offset, 0, rc - r)}" {caster} rgba="0.75 0.75 0.75 1"/>
        <site name="traction{i}" pos="0 0 0" size="0.005"/>
        <body name="wheel_left{i}" pos="{_v(0, half_d, 0)}">
          <joint name="wheel_left{i}" type="hinge" axis="0 1 0" armature="{_f(g.armature)}"/>
          <geom name="wheel_left{i}" {wheel} rgba="0.1 0.1 0.1 1"/>
        </body>
        <body name="wheel_right{i}" pos="{_v(0, -half_d, 0)}">
          <joint name="wheel_right{i}" type="hinge" axis="0 1 0" armature="{_f(g.armature)}"/>
          <geom name="wheel_right{i}" {wheel} rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>{children}
    </body>"""


def sbot_actuator_xml(i: int, geometry: SBotGeometry) -> str:
    """Three velocity servos per s-bot, in the order left wheel, right wheel, turret."""
    g = geometry
    w = f'forcelimited="true" kv="{_f(g.wheel_kv)}" forcerange="{_v(-g.wheel_torque, g.wheel_torque)}"'
    t = f'forcelimited="true" kv="{_f(g.turret_kv)}" forcerange="{_v(-g.turret_torque, g.turret_torque)}"'
    return (
        f'    <velocity name="wheel_left{i}" joint="wheel_left{i}" {w}/>\n'
        f'    <velocity name="wheel_right{i}" joint="wheel_right{i}" {w}/>\n'
        f'    <velocity name="turret{i}" joint="turret{i}" {t}/>\n'
    )


def sbot_sensor_xml(i: int) -> str:
    """The traction sensor: a ``force`` sensor on the chassis site (3 values, chassis frame)."""
    return f'    <force name="traction{i}" site="traction{i}"/>\n'
