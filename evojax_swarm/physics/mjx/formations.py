"""Swarm-bot formations: s-bots linked into lines, squares, stars, or around an object.

Baldassarre et al. 2006 (IEEE TSMC-B), §II-C and §IV: the evolution uses a line of
four s-bots with rigid links (Fig. 3); the generalization tests use a line of six,
a square of four and a "star" of eight (Fig. 13), semi-rigid links (a loosely
closed gripper that pivots on the gripping point, §IV-E) and four s-bots linked to
a passive cylindrical object (Fig. 17).

A :class:`Formation` is pure geometry (turret centres and which s-bot grips which);
:func:`build` turns it into one MJCF document and a compiled ``mujoco.MjModel`` with
the index tables the task needs (:class:`SwarmModel`). Links join turrets (the gripper grips the *turret* of the neighbour):

- ``rigid`` (default): the paper's "rigid joint between the two bodies" made exact:
  every turret (and the object) is part of one rigid body with one free joint, and
  each chassis hangs from its turret on the motorized hinge. Compared with welds
  this halves the degrees of freedom of a line of four (18 instead of 36) and
  removes the 6 constraint rows of every link, which is most of the MJX cost;
- ``weld``: the same links as MuJoCo ``weld`` equalities between free s-bots (soft
  constraints; kept to check ``rigid`` against);
- ``semirigid`` (§IV-E: a *slightly* open gripper, "partially free to move"): linked
  s-bots pivot on the gripping point (the perimeter of the gripped turret) by at most
  ``pivot_range`` degrees either way. The swarm-bot is a kinematic tree: one free
  joint on a root (the s-bot at the centre of the link graph, or the object), and
  every other turret hangs from the one it is linked to on a vertical hinge through
  the gripping point, with the range as a MuJoCo joint limit (one inequality row per
  link, active only at the stop; MJX: ``constraint._efc_limit_slide_hinge``). A link
  that closes a loop (square, star) is a ``connect`` at its gripping point; its
  angle is bounded by the loop's other, limited, pivots. The s-bots gripping an
  object also slide vertically on it (as with ``rigid``, the object rests on the
  floor under its own weight). Linked turrets are parent and child, so MuJoCo never
  collides them; unlinked turrets collide where they can meet (loops, or ranges
  beyond 60 degrees). ``pivot_range=None`` is the free pivot: free s-bots joined by
  ``connect`` equalities (ball-and-socket), bounded only by turret-turret
  cylinder contacts.

With rigid or welded links the turrets never touch, so robot-robot contacts are
pruned entirely: the only contacts are the 4 sphere-plane contacts of each s-bot
(plus the object's cylinder-plane contact).

The Star 8 layout is our reading of Fig. 13(b): a square of four with one more s-bot
gripped on the outer diagonal of each of them.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import mujoco
import numpy as np

from evojax_swarm.physics.mjx.sbot import (
    BODY,
    GROUND,
    SBotGeometry,
    sbot_actuator_xml,
    sbot_xml,
    sbot_sensor_xml,
)
from evojax_swarm.physics.mjx import terrain as terrain_lib
from evojax_swarm.physics.mjx.terrain import Terrain

__all__ = [
    "Formation",
    "SwarmModel",
    "line",
    "square",
    "star",
    "around_object",
    "make_formation",
    "FORMATIONS",
    "build",
    "swarm_mjcf",
]

LINKS = ("rigid", "weld", "semirigid")

#: default pivot range (degrees either way) of a semi-rigid link: the paper gives no
#: angle; 10 degrees reproduces its 4% loss from rigid to semi-rigid links in the
#: line-4 test (benchmarks/results/swarmbot/semirigid_sweep.jsonl)
SEMIRIGID_PIVOT_DEG = 10.0


@dataclasses.dataclass(frozen=True)
class Formation:
    """Turret centres (m, floor plane) and links ``(gripping, gripped)``.

    ``object_radius`` > 0 adds a passive cylinder at the origin; links whose gripped
    index is ``-1`` grip the object instead of an s-bot.
    """

    name: str
    positions: tuple[tuple[float, float], ...]
    links: tuple[tuple[int, int], ...]
    object_radius: float = 0.0
    object_mass: float = 0.1
    object_half_height: float = 0.04
    object_friction: float | None = None  # sliding friction with the floor (None: the s-bots' 0.6)

    @property
    def n_robots(self) -> int:
        return len(self.positions)

    @property
    def has_object(self) -> bool:
        return self.object_radius > 0


def _spacing(geometry: SBotGeometry, gap: float) -> float:
    return 2 * geometry.turret_radius + gap


def line(n: int = 4, gap: float = 0.02, geometry: SBotGeometry = SBotGeometry()) -> Formation:
    """``n`` s-bots in a row along x, each gripping the next (Fig. 3)."""
    if n < 1:
        raise ValueError(f"a line needs n >= 1, got {n}")
    s = _spacing(geometry, gap)
    xs = (np.arange(n) - (n - 1) / 2) * s
    return Formation(f"line{n}", tuple((float(x), 0.0) for x in xs), tuple((i, i + 1) for i in range(n - 1)))


def square(gap: float = 0.02, geometry: SBotGeometry = SBotGeometry()) -> Formation:
    """Four s-bots on the corners of a square, gripping around the ring (Fig. 13a)."""
    h = _spacing(geometry, gap) / 2
    pos = ((-h, -h), (h, -h), (h, h), (-h, h))
    return Formation("square4", pos, ((0, 1), (1, 2), (2, 3), (3, 0)))


def star(gap: float = 0.02, geometry: SBotGeometry = SBotGeometry()) -> Formation:
    """Eight s-bots: a square of four, each gripped by one more on its outer diagonal (Fig. 13b)."""
    s = _spacing(geometry, gap)
    h = s / 2
    core = [(-h, -h), (h, -h), (h, h), (-h, h)]
    arms = []
    for x, y in core:
        d = s / math.sqrt(2)
        arms.append((x + math.copysign(d, x), y + math.copysign(d, y)))
    links = ((0, 1), (1, 2), (2, 3), (3, 0)) + tuple((4 + k, k) for k in range(4))
    return Formation("star8", tuple(core + arms), links)


def around_object(
    n: int = 4,
    object_radius: float = 0.1,
    gap: float = 0.02,
    object_mass: float = 0.1,
    geometry: SBotGeometry = SBotGeometry(),
    object_friction: float | None = None,
) -> Formation:
    """``n`` s-bots evenly around a passive cylinder, each gripping it (Fig. 17). The paper
    says only that "the tests in simulation and in reality used a lightweight object":
    its mass (0.1 kg) and friction (that of the s-bots, 0.6) are ours."""
    r = object_radius + gap + geometry.turret_radius
    pos = tuple((r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n)) for k in range(n))
    return Formation(f"object{n}", pos, tuple((k, -1) for k in range(n)), object_radius, object_mass,
                     object_friction=object_friction)


FORMATIONS = {"line": line, "square": square, "star": star, "object": around_object}


def make_formation(name: str, n: int | None = None, gap: float = 0.02, geometry: SBotGeometry = SBotGeometry()):
    """``"line"`` (n s-bots, default 4), ``"square"``, ``"star"``, ``"object"`` (n around it)."""
    if name == "line":
        return line(4 if n is None else n, gap, geometry)
    if name == "square":
        return square(gap, geometry)
    if name == "star":
        return star(gap, geometry)
    if name == "object":
        return around_object(4 if n is None else n, gap=gap, geometry=geometry)
    raise KeyError(f"unknown formation {name!r} (known: {', '.join(FORMATIONS)})")


def _grip_point(formation: Formation, g: SBotGeometry, a: int, b: int) -> np.ndarray:
    """Where s-bot ``a`` grips ``b`` (an s-bot, or the object if ``b < 0``): xy on b's perimeter."""
    pos = np.asarray(formation.positions, dtype=float)
    centre_b = np.zeros(2) if b < 0 else pos[b]
    radius_b = formation.object_radius if b < 0 else g.turret_radius
    direction = centre_b - pos[a]
    dist = float(np.linalg.norm(direction))
    return pos[a] + direction / dist * (dist - radius_b)


def _spanning_tree(formation: Formation):
    """(root, {child: (parent, link)}, loop-closing links) of the link graph.

    Nodes are the s-bots and ``-1`` (the object); the object is the root when there is
    one, otherwise the s-bot of least eccentricity (the shallowest tree).
    """
    nodes = list(range(formation.n_robots)) + ([-1] if formation.has_object else [])
    adjacent = {v: [] for v in nodes}
    for link in formation.links:
        a, b = link
        adjacent[a].append((b, link))
        adjacent[b].append((a, link))

    def bfs(root):
        parent, order = {root: None}, [root]
        for v in order:
            for w, link in adjacent[v]:
                if w not in parent:
                    parent[w] = (v, link)
                    order.append(w)
        return parent, order

    if formation.has_object:
        root = -1
    else:
        def eccentricity(v):
            parent, order = bfs(v)
            depth = {v: 0}
            for w in order[1:]:
                depth[w] = depth[parent[w][0]] + 1
            return max(depth.values())

        root = min(nodes, key=eccentricity)
    parent, order = bfs(root)
    if len(order) != len(nodes):
        raise ValueError(f"formation {formation.name!r} is not connected")
    tree_links = {p[1] for p in parent.values() if p is not None}
    closing = [link for link in formation.links if link not in tree_links]
    return root, {v: p for v, p in parent.items() if p is not None}, closing


def _pivot_tree(formation, g, pivot_range, timeconst, object_geom, equalities, bump=False) -> str:
    """The semi-rigid swarm-bot as a kinematic tree with limited pivots (see module doc)."""
    if not 0 < pivot_range < 180:
        raise ValueError(f"pivot_range must be in (0, 180) degrees, or 180 or None (free), got {pivot_range}")
    pos = np.asarray(formation.positions, dtype=float)
    zt, h = g.turret_z, formation.object_half_height
    root, parent, closing = _spanning_tree(formation)
    children = {v: [] for v in list(range(formation.n_robots)) + [-1]}
    for v, (p, _) in parent.items():
        children[p].append(v)
    # Unlinked turrets can only meet in a loop, or when pivots fold a line onto itself.
    bits = BODY if (closing or pivot_range > 60 or bump) else 0
    limit = f'limited="true" range="{-pivot_range:.6g} {pivot_range:.6g}" solreflimit="{timeconst:.6g} 1"'

    def centre(v):
        return np.zeros(2) if v < 0 else pos[v]

    def body(v, p):
        if p is None:
            joints = f'<freejoint name="{"object" if v < 0 else f"root{v}"}"/>'
            xyz = (*centre(v), h if v < 0 else zt)
        else:
            link = parent[v][1]
            hinge = _grip_point(formation, g, *link) - centre(v)  # child frame
            joints = f'<joint name="pivot{link[0]}_{link[1]}" type="hinge" axis="0 0 1" pos="{hinge[0]:.6g} {hinge[1]:.6g} 0" {limit}/>'
            dz = 0.0
            if -1 in link:  # the grippers slide vertically on the object: it rests on the floor
                joints = f'<joint name="lift{max(link)}" type="slide" axis="0 0 1"/>' + joints
                dz = (zt - h) if p < 0 else (h - zt)
            xyz = (*(centre(v) - centre(p)), dz)
        nested = "".join(body(c, v) for c in children[v])
        if v < 0:
            return f"""
    <body name="object" pos="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}">
      {joints}
      {object_geom}{nested}
    </body>"""
        return sbot_xml(v, xyz, g, free=False, turret_contype=bits, turret_conaffinity=bits, joints=joints, children=nested)

    for a, b in closing:
        target = "object" if b < 0 else f"turret{b}"
        anchor = _grip_point(formation, g, a, b) - pos[a]
        equalities.append(f'    <connect body1="turret{a}" body2="{target}" anchor="{anchor[0]:.6g} {anchor[1]:.6g} 0"/>\n')
    return body(root, None)


def swarm_mjcf(
    formation: Formation,
    geometry: SBotGeometry = SBotGeometry(),
    links: str = "rigid",
    timestep: float = 0.01,
    contact_timeconst: float = 0.04,
    pivot_range: float | None = SEMIRIGID_PIVOT_DEG,
    terrain: Terrain | None = None,
) -> str:
    """The whole swarm-bot as one MJCF document (all s-bots facing +x at ``qpos0``).

    ``contact_timeconst`` is the contacts' ``solref`` time constant: MuJoCo's default
    0.02 s is only 2 steps of 10 ms, and the s-bots then hop on their wheels while
    dragged sideways (vertical speed up to 0.1 m/s, traction std 1.3 N in the pull
    test); 0.04 s damps that out (0.006 m/s). The semi-rigid pivots' stops use it too.

    ``pivot_range`` (``semirigid`` only): how far linked s-bots pivot on the gripping
    point, degrees either way; ``None`` (or 180) for the free pivot (see the module doc).

    ``terrain``: an arena floor with holes over a lower plane
    (:mod:`evojax_swarm.physics.mjx.terrain`); ``None`` is the flat plane ``z = 0``.
    """
    if links not in LINKS:
        raise ValueError(f"links must be one of {LINKS}, got {links!r}")
    g = geometry
    zt = g.turret_z
    pos = np.asarray(formation.positions, dtype=float)
    n = formation.n_robots
    bodies, actuators, sensors, equalities = [], [], [], []
    for i in range(n):
        actuators.append(sbot_actuator_xml(i, g))
        sensors.append(sbot_sensor_xml(i))
    h = formation.object_half_height
    # MuJoCo takes the larger friction of two geoms unless one has priority: an object
    # with a friction of its own gets priority over the floor (as the casters do).
    mu = g.friction if formation.object_friction is None else formation.object_friction
    priority = "" if formation.object_friction is None else ' priority="1"'
    object_geom = (
        f'<geom name="object" type="cylinder" size="{formation.object_radius:.6g} {h:.6g}" '
        f'mass="{formation.object_mass:.6g}" friction="{mu:.6g} 0.005 0.0001" condim="3"{priority} '
        f'contype="0" conaffinity="{GROUND}" rgba="0.4 0.5 0.8 1"/>'
    )
    if links == "rigid":
        # One rigid body: the turrets (and the object) welded exactly, no constraint rows.
        # The grippers hold the object horizontally only: it slides freely along the
        # vertical, so it rests on the floor with its own weight. Fused rigidly, it
        # would carry most of the swarm-bot's weight (12 of 27 N) and its
        # friction would pin the swarm-bot to the floor.
        centre = pos.mean(axis=0)
        bump = BODY if terrain is not None and terrain.has_obstacles else 0  # turrets against walls, obstacles
        parts = [sbot_xml(i, (pos[i, 0] - centre[0], pos[i, 1] - centre[1], 0.0), g, free=False, turret_contype=bump,
                          turret_conaffinity=bump) for i in range(n)]  # fmt: skip
        if formation.has_object:
            parts.append(f"""
    <body name="object" pos="{-centre[0]:.6g} {-centre[1]:.6g} {h - zt:.6g}">
      <joint name="object_lift" type="slide" axis="0 0 1"/>
      {object_geom}
    </body>""")
        bodies.append(f"""
    <body name="swarmbot" pos="{centre[0]:.6g} {centre[1]:.6g} {zt:.6g}">
      <freejoint name="swarmbot"/>{''.join(parts)}
    </body>""")
    elif links == "semirigid" and pivot_range is not None and pivot_range < 180:
        bump = terrain is not None and terrain.has_obstacles
        bodies.append(_pivot_tree(formation, g, pivot_range, contact_timeconst, object_geom, equalities, bump))
    else:
        bits = BODY if links == "semirigid" or (terrain is not None and terrain.has_obstacles) else 0
        for i in range(n):
            bodies.append(sbot_xml(i, (pos[i, 0], pos[i, 1], zt), g, free=True, turret_contype=bits, turret_conaffinity=bits))
        if formation.has_object:
            bodies.append(f"""
    <body name="object" pos="0 0 {h:.6g}">
      <freejoint name="object"/>
      {object_geom}
    </body>""")
        for a, b in formation.links:
            target = "object" if b < 0 else f"turret{b}"
            if links == "weld":
                equalities.append(f'    <weld body1="turret{a}" body2="{target}"/>\n')
                continue
            anchor = _grip_point(formation, g, a, b) - pos[a]  # on the gripped perimeter, turret-a frame
            equalities.append(
                f'    <connect body1="turret{a}" body2="{target}" anchor="{anchor[0]:.6g} {anchor[1]:.6g} 0"/>\n'
            )
    equality = f"  <equality>\n{''.join(equalities)}  </equality>\n" if equalities else ""
    asset = f"  <asset>\n{terrain.asset_xml()}  </asset>\n" if terrain is not None else ""
    ground = (
        terrain.worldbody_xml()
        if terrain is not None
        else f'    <geom name="floor" type="plane" size="0 0 0.05" friction="{g.friction:.6g} 0.005 0.0001" condim="3" '
        f'contype="{GROUND}" conaffinity="0" rgba="0.8 0.8 0.75 1"/>\n'
    )
    return f"""<mujoco model="swarmbot_{formation.name}_{links}">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="{timestep:.6g}" integrator="Euler" cone="pyramidal" solver="Newton" iterations="1" ls_iterations="4">
    <flag eulerdamp="disable"/>
  </option>
  <visual><global offwidth="640" offheight="480"/></visual>
{asset}  <default>
    <geom solref="{contact_timeconst:.6g} 1"/>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
{ground}{''.join(bodies)}
  </worldbody>
{equality}  <actuator>
{''.join(actuators)}  </actuator>
  <sensor>
{''.join(sensors)}  </sensor>
</mujoco>
"""


@dataclasses.dataclass(frozen=True, eq=False)
class SwarmModel:
    """A compiled swarm-bot and where each s-bot lives in it (host-side, numpy indices).

    Per s-bot arrays have length ``n_robots``; actuators are ``3 i + (0, 1, 2)`` =
    (left wheel, right wheel, turret), the traction sensor ``sensor_adr[i] + (0, 1, 2)``
    (chassis frame: front, left, up). ``root_qpos`` are the free joints: the rigid
    body of a ``rigid`` swarm-bot, the root of a semi-rigid tree (an s-bot or the
    object), otherwise every s-bot's turret. Where ``roots_are_centroid``, their mean
    ``xy`` is the centroid of the s-bots; otherwise (a semi-rigid tree) the centroid
    is the mean of the turrets' ``xpos`` (forward kinematics of ``qpos``).
    """

    xml: str
    model: mujoco.MjModel
    formation: Formation
    geometry: SBotGeometry
    links: str
    pivot_range: float | None  # semirigid: degrees either way (None: free pivot); else None
    roots_are_centroid: bool
    root_qpos: np.ndarray  # i32[k]: qpos address (xyz, quat) of the free joints
    turret_qpos: np.ndarray  # i32[n]: turret-chassis angle (turret relative to chassis)
    turret_dof: np.ndarray  # i32[n]
    chassis_body: np.ndarray  # i32[n]
    turret_body: np.ndarray  # i32[n]
    traction_site: np.ndarray  # i32[n]
    sensor_adr: np.ndarray  # i32[n]
    object_body: int  # -1 without object
    qpos_rest: np.ndarray  # f64[nq]: qpos0 settled on the floor (0.5 s of C MuJoCo, motors off)
    terrain: Terrain | None = None  # the arena (None: the flat plane z = 0)

    @property
    def n_robots(self) -> int:
        return self.formation.n_robots


@functools.lru_cache(maxsize=64)
def build(
    formation: Formation,
    geometry: SBotGeometry = SBotGeometry(),
    links: str = "rigid",
    timestep: float = 0.01,
    contact_timeconst: float = 0.04,
    pivot_range: float | None = SEMIRIGID_PIVOT_DEG,
    terrain: Terrain | None = None,
) -> SwarmModel:
    """Compile ``formation`` (cached: the same arguments give the same object).

    With a ``terrain``, the rest pose is settled on its arena at the origin (which must
    be floor)."""
    if links != "semirigid" or (pivot_range is not None and pivot_range >= 180):
        pivot_range = None  # only semi-rigid links pivot; 180 degrees is the free pivot
    xml = swarm_mjcf(formation, geometry, links, timestep, contact_timeconst, pivot_range, terrain)
    tree = links == "semirigid" and pivot_range is not None
    model = mujoco.MjModel.from_xml_string(xml)
    if terrain is not None:  # MJX's broad phase: only the sphere-box pairs that can touch at once
        pairs = terrain_lib.max_geom_pairs(model, terrain)
        if pairs is not None:
            xml = xml.replace("</mujoco>", f'  <custom><numeric name="max_geom_pairs" data="{pairs}"/></custom>\n</mujoco>')
            model = mujoco.MjModel.from_xml_string(xml)
    n = formation.n_robots

    def ids(kind, names):
        out = [mujoco.mj_name2id(model, kind, name) for name in names]
        if min(out) < 0:  # pragma: no cover - a builder bug
            raise RuntimeError(f"missing {names}")
        return np.asarray(out, np.int32)

    J, B, S = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_SITE
    if links == "rigid":
        roots = ids(J, ["swarmbot"])
    elif tree:
        root = _spanning_tree(formation)[0]
        roots = ids(J, ["object" if root < 0 else f"root{root}"])
    else:
        roots = ids(J, [f"root{i}" for i in range(n)])
    turret = ids(J, [f"turret{i}" for i in range(n)])
    sensor = ids(mujoco.mjtObj.mjOBJ_SENSOR, [f"traction{i}" for i in range(n)])
    # qpos0 has every wheel and caster exactly at contact distance 0, on the edge of
    # activation, where MJX and C (and float32 and float64) resolve the first impact
    # differently; episodes start from the settled pose instead.
    rest = mujoco.MjData(model)
    for _ in range(int(round(0.5 / model.opt.timestep))):
        mujoco.mj_step(model, rest)
    return SwarmModel(
        xml=xml,
        model=model,
        formation=formation,
        geometry=geometry,
        links=links,
        pivot_range=pivot_range,
        roots_are_centroid=not tree,
        root_qpos=model.jnt_qposadr[roots].astype(np.int32),
        turret_qpos=model.jnt_qposadr[turret].astype(np.int32),
        turret_dof=model.jnt_dofadr[turret].astype(np.int32),
        chassis_body=ids(B, [f"chassis{i}" for i in range(n)]),
        turret_body=ids(B, [f"turret{i}" for i in range(n)]),
        traction_site=ids(S, [f"traction{i}" for i in range(n)]),
        sensor_adr=model.sensor_adr[sensor].astype(np.int32),
        object_body=mujoco.mj_name2id(model, B, "object") if formation.has_object else -1,
        qpos_rest=rest.qpos.copy(),
        terrain=terrain,
    )
