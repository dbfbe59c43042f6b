"""Five ants in one MJCF scene, in a cross formation (MJX and C MuJoCo).

Pagliuca, Vitanza et al., "Enhancing Aggregation in Locomotor Multi-Agent Systems"
(seed 004), §4 and Fig. 1: five AntBullet robots start in a cross, one in the
centre and four around it. Two ants are modelled, chosen by name (:data:`ANT_MODELS`,
the task's ``ant_model``); both share the standard MuJoCo ant's body (gym's and brax's
``ant``, written here from its dimensions) and differ in the numbers of
:class:`AntGeometry`:

- ``"antbullet"``: the ant of PyBullet's ``AntBulletEnv``, which the paper extends. Each
  number and where it was read (bulletphysics/bullet3 at 6c888f4, 2025-01-29):

  - hips +-40 deg, ankles 30..100 deg (legs 1 and 4; -100..-30 for legs 2 and 3):
    ``examples/pybullet/gym/pybullet_data/mjcf/ant.xml`` (the same file as
    ``data/mjcf/ant.xml``), the joints' ``range``;
  - geom friction 1.5: ant.xml's default class (``friction="1.5 0.1 0.1"``; pybullet's
    MJCF importer, ``examples/Importers/ImportMJCFDemo/BulletMJCFImporter.cpp``, takes
    the first number as the lateral friction). The floor is the stadium's plane with
    ``lateralFriction=0.8`` (``pybullet_envs/scene_stadium.py``), and Bullet combines
    two frictions by their product (``btManifoldResult::calculateCombinedFriction`` in
    ``src/BulletCollision/CollisionDispatch/btManifoldResult.cpp``), so an ant's floor
    contact has friction 1.5 x 0.8 = 1.2. MuJoCo takes the larger of two geoms'
    frictions unless one has the higher ``priority``: the floor here has priority 1
    and friction 1.2, so every floor contact gets Bullet's 1.2, and the ant's geoms
    keep ant.xml's 1.5 (they touch the floor only; ant-ant contacts are frictionless);
  - torque ``power * power_coef`` = 2.5 x 100 = 250 N m per unit command, the command
    clipped to [-1, 1]: ``Ant(power=2.5)`` and ``WalkerBase.apply_action`` in
    ``pybullet_envs/robot_locomotors.py``, ``power_coef = 100.0`` for every joint in
    ``XmlBasedRobot.addToScene`` (``pybullet_envs/robot_bases.py``); ant.xml's motor
    ``gear="150"`` is never read (pybullet sets the torque itself). Here: motors of
    gear 250;
  - no foot geoms: ant.xml's shins are bare capsules, whose end caps (hemispheres of
    radius 0.08 m) stand on the floor. The floor contact here is a massless sphere of
    the same radius at the shin's tip (``foot_radius``), the cap itself as a contact
    geom: the same contact point and distance while the tip is the shin's lowest
    point (always, with the torso level and the ankle in 30..100 deg), one contact slot
    where MJX's capsule-plane would allocate two;
  - density 5, armature 1, damping 1, torso radius 0.25 m at 0.75 m, the legs'
    dimensions: ant.xml, as the standard ant's;
  - not modelled: ant.xml's geom ``margin="0.01"`` (Bullet's collision margin, not
    MuJoCo's contact-activation distance), the spinning and rolling frictions 0.1
    (condim 3 has none), the stadium's restitution 0.5 (times the ant's 0: no bounce)
    and Bullet's gravity of 9.8 (MuJoCo's 9.81);

- ``"v1"``: the ant of the runs committed before the AntBullet model (the ``rest``
  variant scenarios keep it): the standard MuJoCo ant's hips +-30 deg, ankles
  30..70 deg, friction 1 (floor included), motors of gear 150, with the same foot
  spheres.

The body, as both build it:

- torso: a sphere of radius 0.25 m with a free joint;
- four legs along the diagonals (leg 1 at +x+y, 2 at -x+y, 3 at -x-y, 4 at +x-y,
  the standard ant's front_left, front_right, left_back and right_back legs),
  each three capsules of radius 0.08 m and horizontal extents 0.2, 0.2 and
  0.4 m per axis (lengths 0.28, 0.28, 0.57 m): a fixed one on the torso, a thigh
  on the vertical hip hinge (range +-``hip_range``), a shin on the horizontal ankle
  hinge (``ankle_range``, towards the floor), with a massless foot sphere of radius
  0.08 m at the shin's tip (the contact geom, above);
- geoms of density 5, friction ``friction``; hinges with armature 1, damping 1;
  motors of gear ``gear``, control in [-1, 1]. Joint and actuator order per ant:
  hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3, hip_4, ankle_4 (the order of the
  AntBullet observation's joint block and of its action vector).

Physics step ``timestep`` defaults to AntBullet's 0.0165 / 4 s (4 substeps per
0.0165 s control step).

Solver: CG, 4 iterations, 4 line-search steps (:data:`SOLVER`, the task's default),
chosen for speed and fidelity (stability against C MuJoCo's default solver); the
measurements are in ``benchmarks/results/NOTES.md``. CG needs no Hessian and no
Cholesky: its preconditioner is ``M^-1``, the sparse LDL that the step factors
anyway, and an iteration costs ``J p`` and ``J^T f``, where Newton would build the
``70 x 70`` Hessian ``M + J^T D J`` and factor it in every iteration. So there is no
factorisation of the Hessian, and no path to the CPU LAPACK deadlock of :mod:`.stepping`.

Size of one MJX step (``benchmarks/mjx_ants.py structure`` counts it): ``nv = 70``;
contact slots: 20 foot-floor (condim 3) + 5 torso-floor with ``torso_floor`` +
``3 * max_ant_pairs`` ant-ant (condim 1); constraint rows: 4 per floor contact
(pyramidal), 40 joint-limit rows (every hinge, always present) and one per ant-ant
slot. MJX's dense linear algebra costs the same per world at any batch size, where C
MuJoCo builds only the rows that are active.

Start pose (``start_qpos``): ``"rest"`` has the hips at 0, the ankles at the middle of
their ranges and the feet ``drop`` above the floor; ``"antbullet"`` is AntBullet's
reset (``WalkerBase.robot_specific_reset`` in pybullet's
``pybullet_envs/robot_locomotors.py``): every hinge at its zero angle (the ankles
below their ranges, legs horizontal; the limits push them down in the first steps)
and the torso at ant.xml's 0.75 m. Either gets U(-0.1, 0.1) rad on every hinge from
the task's reset.

Contacts, pruned for MJX (its cost grows with every candidate pair, each one a
fixed contact slot and constraint rows, whether touching or not):

- floor: the four foot spheres of every ant (sphere-plane, one contact each: 20
  contacts, condim 3). The thighs and shins never reach the floor before the torso
  or a foot does while the ankles point the shins down (30..70 deg, or 30..100 deg
  for AntBullet's: beyond 90 deg the tip is still the shin's lowest point). The
  torso's floor contact is built only with ``torso_floor=True``: a torso on the floor (below its radius of
  0.25 m) is below AntBullet's fall height of 0.26 m, so the episode has ended by
  the end of that control step and nothing after it is scored; without it, 5
  contacts and 20 constraint rows fewer;
- ant-ant: explicit ``<pair>`` s between the torso and the four shins of two
  different ants (torso-torso, torso-shin, shin-shin: 25 pairs per pair of ants,
  250 in all), frictionless (condim 1: one constraint row per contact, ants push
  but never grip each other). MJX's broad phase keeps only the ``max_ant_pairs``
  closest pairs of each geom-type group (custom numeric ``max_geom_pairs``;
  three groups: sphere-sphere, sphere-capsule, capsule-capsule), so an ant-ant
  interaction costs ``3 * max_ant_pairs`` rows instead of 250. The inner leg
  segments (within 0.57 m of the torso centre) are shielded by the torso and the
  shins, whose tips reach farthest;
- no self-collisions inside one ant: none is built (MJX's pair list has no geom pair
  of two bodies of one ant). AntBullet loads its ant with Bullet's self-collision
  flags excluding every parent link, so only segments of different legs could meet,
  and they cannot within the hip ranges: the closest pair, two adjacent thighs
  turned towards each other (their directions stay 10 deg apart at AntBullet's
  +-40 deg), stays 0.4 m apart at the hips and diverges (radius 0.08 m).

Spacing of the cross (centre to each outer ant, along x and y): the paper gives
none (Fig. 1 shows the cross). In ``"v1"``'s rest pose a foot tip lies 0.66 m along x and y
from its torso centre (0.4 m of fixed capsule and thigh plus the shin at 50 deg), so
two ants closer than 2 (0.66 + 0.08) = 1.47 m along an axis start with interlocked
feet; in AntBullet's pose (legs horizontal) the tips lie 0.8 m out, 1.76 m
(:func:`min_spacing`); with the hips swinging +-30 deg (``"v1"``) the legs of
neighbours sweep up to ~0.85 m out, farther with AntBullet's +-40 deg. The default
2.0 m is the smallest round spacing that keeps neighbours clear of each other at the start in either pose, and it is above the
fitness' target distance (1.5 m), so a swarm that keeps its initial formation earns
no D (Fig. 3: D stays at zero; on any cross only the centre ant can score D, and only
within ~5 cm of 1.5 m: ``benchmarks/results/ant_aggregation_d_range/``).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import mujoco
import numpy as np

from evojax_swarm.physics.mjx.stepping import SolverOptions

__all__ = [
    "AntGeometry",
    "ANT_MODELS",
    "AntSwarmModel",
    "cross_formation",
    "ant_mjcf",
    "swarm_mjcf",
    "build",
    "N_JOINTS",
    "N_FEET",
    "ANTBULLET_DT",
    "SOLVER",
    "ANTBULLET_START_HEIGHT",
    "start_qpos",
    "min_spacing",
]

N_JOINTS = 8
N_FEET = 4
#: AntBullet's control step: 4 physics steps of 0.0165 / 4 s (frame skip 4)
ANTBULLET_DT = 0.0165
#: leg directions (unit x, y signs) in the standard ant's order
LEG_SIGNS = ((1, 1), (-1, 1), (-1, -1), (1, -1))
#: the sign of each leg's ankle range: positive angles lower the shins of legs 1 and 4
ANKLE_SIGNS = (1, -1, -1, 1)
#: the ant's solver options (module docstring, "Solver"): CG, 4 iterations, 4 line-search steps
SOLVER = SolverOptions(solver="cg", iterations=4, ls_iterations=4)
#: m: the torso height of AntBullet's reset (pybullet_data's mjcf/ant.xml, torso pos "0 0 0.75")
ANTBULLET_START_HEIGHT = 0.75


@dataclasses.dataclass(frozen=True)
class AntGeometry:
    """One ant model's numbers (m, degrees, N m per unit control); the defaults are ``"v1"``'s
    (:data:`ANT_MODELS`; module docstring)."""

    torso_radius: float = 0.25
    leg_radius: float = 0.08
    fixed_extent: float = 0.2  # per axis: the capsule fixed on the torso
    thigh_extent: float = 0.2
    shin_extent: float = 0.4
    foot_radius: float = 0.08
    density: float = 5.0
    gear: float = 150.0
    armature: float = 1.0
    damping: float = 1.0
    hip_range: float = 30.0  # degrees: every hip turns in [-hip_range, hip_range]
    ankle_range: tuple[float, float] = (30.0, 70.0)  # degrees, legs 1 and 4 (legs 2 and 3: negated)
    friction: tuple[float, float, float] = (1.0, 0.5, 0.5)  # the ant's geoms (sliding, torsional, rolling)
    floor_friction: float | None = None  # the floor contacts' sliding friction (None: MuJoCo's max of the two)
    ankle_rest: float = 50.0  # degrees: the middle of the ankle ranges
    drop: float = 0.05  # m above the pose whose feet just touch the floor

    @property
    def ankle_ranges(self) -> tuple[tuple[float, float], ...]:
        """Each leg's ankle range in degrees, pointing its shin towards the floor."""
        lo, hi = self.ankle_range
        return tuple((lo, hi) if sign > 0 else (-hi, -lo) for sign in ANKLE_SIGNS)

    @property
    def shin_length(self) -> float:
        return self.shin_extent * math.sqrt(2.0)

    @property
    def rest_height(self) -> float:
        """Torso height at which the feet of the rest pose (hips 0, ankles at rest) touch the floor."""
        return self.shin_length * math.sin(math.radians(self.ankle_rest)) + self.foot_radius


#: the ant models by name (module docstring): the task's ``ant_model``
ANT_MODELS = {
    "v1": AntGeometry(),
    "antbullet": AntGeometry(gear=250.0, hip_range=40.0, ankle_range=(30.0, 100.0), friction=(1.5, 0.1, 0.1),
                             floor_friction=1.2, ankle_rest=65.0),
}


def cross_formation(spacing: float = 2.0) -> np.ndarray:
    """f64[5, 2]: torso positions of the cross: centre, then +x, +y, -x, -y at ``spacing``."""
    return np.array([[0.0, 0.0], [spacing, 0.0], [0.0, spacing], [-spacing, 0.0], [0.0, -spacing]])


def _f(x: float) -> str:
    return f"{x:.6g}"


def ant_mjcf(prefix: str, xy, geometry: AntGeometry = AntGeometry(), torso_floor: bool = False) -> str:
    """One ant's ``<body>`` with every name prefixed by ``prefix``, torso above ``xy``
    (``torso_floor``: the torso collides with the floor)."""
    g = geometry
    z = g.rest_height + g.drop
    out = [
        f'<body name="{prefix}torso" pos="{_f(xy[0])} {_f(xy[1])} {_f(z)}">',
        f'  <freejoint name="{prefix}root"/>',
        f'  <geom name="{prefix}torso_geom" type="sphere" size="{_f(g.torso_radius)}" contype="0" '
        f'conaffinity="{int(torso_floor)}"/>',
    ]
    for k, ((sx, sy), ankle) in enumerate(zip(LEG_SIGNS, g.ankle_ranges), start=1):
        a, t, s = g.fixed_extent, g.thigh_extent, g.shin_extent
        # the axis h x d (h the leg direction, d down) with the sign the standard
        # ant uses: positive angles lower the shins of legs 1 and 4, negative 2 and 3
        ankle_axis = {1: "-1 1 0", 2: "1 1 0", 3: "-1 1 0", 4: "1 1 0"}[k]
        out += [
            f'  <body name="{prefix}leg{k}">',
            f'    <geom name="{prefix}fixed{k}" type="capsule" size="{_f(g.leg_radius)}" '
            f'fromto="0 0 0 {_f(sx * a)} {_f(sy * a)} 0"/>',
            f'    <body name="{prefix}thigh{k}" pos="{_f(sx * a)} {_f(sy * a)} 0">',
            f'      <joint name="{prefix}hip_{k}" type="hinge" axis="0 0 1" range="{_f(-g.hip_range)} {_f(g.hip_range)}"/>',
            f'      <geom name="{prefix}thigh{k}_geom" type="capsule" size="{_f(g.leg_radius)}" '
            f'fromto="0 0 0 {_f(sx * t)} {_f(sy * t)} 0"/>',
            f'      <body name="{prefix}shin{k}" pos="{_f(sx * t)} {_f(sy * t)} 0">',
            f'        <joint name="{prefix}ankle_{k}" type="hinge" axis="{ankle_axis}" range="{_f(ankle[0])} {_f(ankle[1])}"/>',
            f'        <geom name="{prefix}shin{k}_geom" type="capsule" size="{_f(g.leg_radius)}" '
            f'fromto="0 0 0 {_f(sx * s)} {_f(sy * s)} 0"/>',
            f'        <geom name="{prefix}foot{k}" type="sphere" size="{_f(g.foot_radius)}" '
            f'pos="{_f(sx * s)} {_f(sy * s)} 0" mass="0" contype="0" conaffinity="1"/>',
            "      </body>",
            "    </body>",
            "  </body>",
        ]
    out.append("</body>")
    return "\n".join(out)


def _ant_pairs(prefixes: list[str]) -> list[str]:
    lines = []
    parts = lambda p: [f"{p}torso_geom"] + [f"{p}shin{k}_geom" for k in range(1, N_FEET + 1)]  # noqa: E731
    for i, a in enumerate(prefixes):
        for b in prefixes[i + 1 :]:
            for ga in parts(a):
                for gb in parts(b):
                    lines.append(f'<pair geom1="{ga}" geom2="{gb}" condim="1"/>')
    return lines


def swarm_mjcf(
    positions: np.ndarray,
    geometry: AntGeometry = AntGeometry(),
    timestep: float = ANTBULLET_DT / 4,
    max_ant_pairs: int = 8,
    ant_contacts: bool = True,
    torso_floor: bool = False,
) -> str:
    """The MJCF document: floor, ``len(positions)`` ants (prefixes ``ant0_`` ...), motors, pairs."""
    g = geometry
    prefixes = [f"ant{i}_" for i in range(len(positions))]
    ants = "\n".join(ant_mjcf(p, xy, g, torso_floor) for p, xy in zip(prefixes, positions))
    motors = []
    for p in prefixes:
        for k in range(1, N_FEET + 1):
            for joint in (f"hip_{k}", f"ankle_{k}"):
                motors.append(f'<motor name="{p}{joint}" joint="{p}{joint}" gear="{_f(g.gear)}" ctrlrange="-1 1" ctrllimited="true"/>')
    pairs = _ant_pairs(prefixes) if ant_contacts else []
    custom = f'<custom><numeric name="max_geom_pairs" data="{int(max_ant_pairs)}"/></custom>' if pairs else ""
    friction = " ".join(_f(x) for x in g.friction)
    # a floor of higher priority gives every floor contact its own friction (Bullet's product; docstring)
    floor = ("" if g.floor_friction is None else
             f' priority="1" friction="{_f(g.floor_friction)} {_f(g.friction[1])} {_f(g.friction[2])}"')
    return f"""<mujoco model="ant_swarm">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="{_f(timestep)}"/>
  {custom}
  <default>
    <joint limited="true" armature="{_f(g.armature)}" damping="{_f(g.damping)}"/>
    <geom contype="0" conaffinity="0" condim="3" density="{_f(g.density)}" friction="{friction}" rgba="0.8 0.6 0.4 1"/>
  </default>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="0"{floor} rgba="0.6 0.6 0.6 1"/>
{ants}
  </worldbody>
  <contact>
    {chr(10).join(pairs)}
  </contact>
  <actuator>
    {chr(10).join(motors)}
  </actuator>
</mujoco>
"""


@dataclasses.dataclass(frozen=True, eq=False)
class AntSwarmModel:
    """A compiled ant swarm and where each ant lives in it (host-side numpy index tables).

    Per-ant tables have a leading axis of ``n_ants``; joints, dofs and actuators are
    in the order hip_1, ankle_1, ..., hip_4, ankle_4; feet in leg order 1..4.
    """

    xml: str
    model: mujoco.MjModel
    geometry: AntGeometry
    start_xy: np.ndarray  # f64[n, 2]: torso positions of the formation
    root_qpos: np.ndarray  # i32[n]: qpos address of each free joint (x, y, z, qw, qx, qy, qz)
    root_dof: np.ndarray  # i32[n]: dof address of each free joint (vx, vy, vz world; wx, wy, wz local)
    hinge_qpos: np.ndarray  # i32[n, 8]
    hinge_dof: np.ndarray  # i32[n, 8]
    hinge_range: np.ndarray  # f64[8, 2]: radians, the same for every ant
    actuator: np.ndarray  # i32[n, 8]
    torso_body: np.ndarray  # i32[n]
    ant_bodies: np.ndarray  # i32[n, 13]: torso and the 12 leg bodies of each ant
    foot_geom: np.ndarray  # i32[n, 4]
    qpos_init: np.ndarray  # f64[nq]: the start pose (hips 0, ankles at rest, feet ``drop`` above the floor)

    @property
    def n_ants(self) -> int:
        return len(self.start_xy)

    @property
    def hinge_qpos_init(self) -> np.ndarray:
        """f64[8]: one ant's joint angles in the start pose."""
        return self.qpos_init[self.hinge_qpos[0]]


@functools.lru_cache(maxsize=16)
def build(
    spacing: float = 2.0,
    timestep: float = ANTBULLET_DT / 4,
    geometry: AntGeometry = AntGeometry(),
    max_ant_pairs: int = 8,
    ant_contacts: bool = True,
    n_ants: int = 5,
    torso_floor: bool = False,
) -> AntSwarmModel:
    """Compile the cross of five ants (cached: the same arguments give the same object).

    ``n_ants < 5`` keeps the first ants of the cross (centre first); for tests.
    """
    if not 1 <= n_ants <= 5:
        raise ValueError(f"the cross holds 1 to 5 ants, got {n_ants}")
    positions = cross_formation(spacing)[:n_ants]
    xml = swarm_mjcf(positions, geometry, timestep, max_ant_pairs, ant_contacts, torso_floor)
    model = mujoco.MjModel.from_xml_string(xml)
    n = n_ants

    def ids(kind, names):
        out = np.asarray([mujoco.mj_name2id(model, kind, name) for name in names], np.int32)
        if out.min() < 0:  # pragma: no cover - a builder bug
            raise RuntimeError(f"missing {names}")
        return out

    J, B, G, A = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_ACTUATOR
    joint_names = [f"{j}_{k}" for k in range(1, N_FEET + 1) for j in ("hip", "ankle")]
    roots = ids(J, [f"ant{i}_root" for i in range(n)])
    hinges = np.stack([ids(J, [f"ant{i}_{j}" for j in joint_names]) for i in range(n)])
    bodies = np.stack([
        ids(B, [f"ant{i}_torso"] + [f"ant{i}_{part}{k}" for k in range(1, N_FEET + 1) for part in ("leg", "thigh", "shin")])
        for i in range(n)
    ])
    qpos = model.qpos0.copy()
    rest = np.array([0.0 if j.startswith("hip") else math.copysign(math.radians(geometry.ankle_rest),
                                                                    ANKLE_SIGNS[int(j[-1]) - 1])
                     for j in joint_names])
    for i in range(n):
        qpos[model.jnt_qposadr[hinges[i]]] = rest
    return AntSwarmModel(
        xml=xml,
        model=model,
        geometry=geometry,
        start_xy=positions,
        root_qpos=model.jnt_qposadr[roots].astype(np.int32),
        root_dof=model.jnt_dofadr[roots].astype(np.int32),
        hinge_qpos=model.jnt_qposadr[hinges].astype(np.int32),
        hinge_dof=model.jnt_dofadr[hinges].astype(np.int32),
        hinge_range=model.jnt_range[hinges[0]].astype(np.float64),
        actuator=np.stack([ids(A, [f"ant{i}_{j}" for j in joint_names]) for i in range(n)]),
        torso_body=bodies[:, 0].copy(),
        ant_bodies=bodies,
        foot_geom=np.stack([ids(G, [f"ant{i}_foot{k}" for k in range(1, N_FEET + 1)]) for i in range(n)]),
        qpos_init=qpos,
    )


def start_qpos(swarm: AntSwarmModel, pose: str) -> np.ndarray:
    """f64[nq]: the start pose ``pose`` (module docstring, "Start pose"), before the joint noise."""
    if pose == "rest":
        return swarm.qpos_init.copy()
    if pose == "antbullet":
        qpos = swarm.qpos_init.copy()
        qpos[swarm.hinge_qpos.reshape(-1)] = 0.0
        qpos[swarm.root_qpos + 2] = ANTBULLET_START_HEIGHT
        return qpos
    raise ValueError(f"unknown start pose {pose!r} (known: rest, antbullet)")


def min_spacing(pose: str, geometry: AntGeometry = AntGeometry()) -> float:
    """m: the cross spacing below which two neighbours' leg tips overlap in the start pose
    ``pose`` (hips at 0): the tips facing each other lie at the same |y|, each ``reach``
    along x from its torso, with radius ``leg_radius`` (rest: 1.47 m for ``"v1"``'s ankles at
    50 deg, 1.30 m for ``"antbullet"``'s at 65 deg; antbullet: 1.76 m for either)."""
    g = geometry
    ankle = math.radians(g.ankle_rest) if pose == "rest" else 0.0
    reach = g.fixed_extent + g.thigh_extent + g.shin_extent * math.cos(ankle)
    return 2.0 * (reach + g.leg_radius)
