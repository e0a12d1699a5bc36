"""A neutral yardstick for a retargeted clip: how the robot moved, against the person.

Everything here is computed from the human clip, the robot trajectory, the robot model
and the mapping alone, never from the retargeter's internal state, so any trajectory can
be scored the same way: this package's, or another tool's given as joint names, joint
rows and a root pose (:class:`~robot_ik.retarget.trajectory.Trajectory`). The metrics:

* **limb-direction error** [deg]: the angle between each human segment (upper arm,
  forearm, thigh, shank, trunk) and the robot's link-to-link direction between the
  frames the mapping binds to the same human joints (:func:`limb_segments`), both in the
  robot's world after the capture-to-world rotation ``A`` (up axis and heading) the
  retargeter used. Scale-free: it compares any robot with the person.
* **planted-foot speed** [mm/s]: horizontal speed of each robot sole over the frame
  pairs where the *human's* foot is planted (:func:`planted_feet`: every joint of the
  foot low and slow, thresholds in units of the human's leg length, the usual
  height-and-velocity contact labelling of mocap feet, e.g. Harvey et al. 2020 for
  LAFAN1); and the share of those frames the trajectory's own contact flags held.
* **floor**: the lowest sole point over the clip, frames with a sole more than 5 mm
  under the floor ``z = 0``, and frames with both soles more than 3 cm above it while
  the human has a foot planted. A foot's lowest point is that of its collision geometry
  (its sole site where it has none); its speed is measured at its sole site, or, for a
  foot frame that is a body, at the middle of the footprint under its collision geometry
  (:class:`SoleGeometry`).
* **self-collision**: frames where two bodies that are not the same rigid body nor
  parent and child penetrate deeper than 5 mm (MuJoCo's own collision detection,
  ``mj_collision``, with the model's filters), the worst depth and the pairs.
* **smoothness**: p99 over frames of the fastest joint's speed [rad/s] and
  acceleration [rad/s²], and frames at the joint velocity limit.
* **error to the scaled targets** [mm]: the trajectory's own per-frame IK residual,
  which says how well IK hit the targets it was given, not how the robot moves like
  the person (``None`` where the trajectory does not carry it).

Every value is a plain float, int, string or ``None`` (where undefined): the result is
JSON as it is and never holds NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError
from robot_ik.retarget.calibrate import headings, yaw_matrix
from robot_ik.retarget.human import HumanMotion
from robot_ik.retarget.mapping import RetargetMap
from robot_ik.retarget.trajectory import Flag, Trajectory
from robot_ik.robot import Robot
from robot_ik.rotations import quat_to_matrix

if TYPE_CHECKING:
    from robot_ik.retarget.calibrate import Calibration

FloatArray = NDArray[np.float64]

__all__ = [
    "PENETRATION_DEPTH",
    "QualityThresholds",
    "RetargetQuality",
    "Segment",
    "SoleGeometry",
    "assess",
    "body_origins_in_base_frame",
    "direction_angles",
    "limb_segments",
    "planted_feet",
]

PENETRATION_DEPTH = 0.005  # [m] deeper than this counts, under the floor and between bodies

# Joint roles by base name (side prefix removed, lower case); a lower rank wins when two
# keypoints of one side claim the same role ("LeftShoulder" is the upper arm's root in
# the 3ds Max-friendly CMU naming, the collar bone in LAFAN1 and MotionBuilder's).
_ROLES: dict[str, tuple[str, int]] = {
    "arm": ("shoulder", 0),
    "upperarm": ("shoulder", 0),
    "humerus": ("shoulder", 0),
    "shoulder": ("shoulder", 1),
    "forearm": ("elbow", 0),
    "lowerarm": ("elbow", 0),
    "radius": ("elbow", 1),
    "elbow": ("elbow", 0),
    "hand": ("wrist", 0),
    "wrist": ("wrist", 0),
    "upleg": ("hip", 0),
    "upperleg": ("hip", 0),
    "thigh": ("hip", 0),
    "femur": ("hip", 0),
    "hip": ("hip", 0),
    "leg": ("knee", 0),
    "lowerleg": ("knee", 0),
    "knee": ("knee", 0),
    "tibia": ("knee", 0),
    "shin": ("knee", 0),
    "foot": ("ankle", 0),
    "ankle": ("ankle", 0),
    "neck": ("neck", 0),
    "lowerneck": ("neck", 0),
    "neck1": ("neck", 1),
    "spine2": ("neck", 2),
    "chest2": ("neck", 2),
    "spine1": ("neck", 3),
    "chest": ("neck", 3),
    "head": ("neck", 4),
}
# (segment kind, role of its start, role of its end, sided)
_SEGMENTS = (
    ("upper_arm", "shoulder", "elbow", True),
    ("forearm", "elbow", "wrist", True),
    ("thigh", "hip", "knee", True),
    ("shank", "knee", "ankle", True),
    ("trunk", "root", "neck", False),
)


@dataclass(frozen=True)
class Segment:
    """A human segment and the robot frames that stand for its two ends.

    Attributes:
        name: ``"left_upper_arm"``, ..., ``"trunk"``.
        kind: ``"upper_arm"``, ``"forearm"``, ``"thigh"``, ``"shank"`` or ``"trunk"``.
        human: the human joints at its start and end.
        robot: the mapping's keypoints (by name) at its start and end: a robot frame,
            or a point on one (a keypoint ``offset``).
    """

    name: str
    kind: str
    human: tuple[str, str]
    robot: tuple[str, str]


@dataclass(frozen=True)
class QualityThresholds:
    """Thresholds of the yardstick.

    Attributes:
        planted_height: a human foot joint is low within this height above its lowest
            point over the clip, in units of the human's leg length (0.06: 5 cm on a
            0.85 m leg).
        planted_speed: and slow below this speed, in leg lengths per second (0.25:
            0.21 m/s on a 0.85 m leg).
        penetration: depth under the floor or between bodies that counts [m].
        floating: height above the floor of a sole that floats [m].
        velocity_fraction: a frame is at the velocity limit when its fastest joint
            moves at this fraction of the limit or more.
    """

    planted_height: float = 0.06
    planted_speed: float = 0.25
    penetration: float = PENETRATION_DEPTH
    floating: float = 0.03
    velocity_fraction: float = 0.99


@dataclass(frozen=True)
class RetargetQuality:
    """The yardstick of one clip (see the module docstring); every part JSON-ready.

    Attributes:
        frames: frames scored.
        limb_direction: ``{"mean_deg", "p95_deg", "segments": {name: {...}}, "kinds":
            {kind: {...}}}``.
        planted_foot: ``{"frames", "mean_mmps", "median_mmps", "held_fraction", "feet"}``.
        floor: ``{"lowest_sole_mm", "frames_below", "frames_floating", "soles"}``.
        self_collision: ``{"frames", "worst_depth_mm", "worst_pair", "pairs"}``.
        smoothness: ``{"p99_speed_radps", "p99_accel_radps2", "max_speed_radps",
            "frames_at_velocity_limit", "velocity_limit_radps"}``.
        target_error: ``{"mean_mm", "max_mm"}`` (values ``None`` where unknown).
    """

    frames: int
    limb_direction: dict[str, Any]
    planted_foot: dict[str, Any]
    floor: dict[str, Any]
    self_collision: dict[str, Any]
    smoothness: dict[str, Any]
    target_error: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """The yardstick as a plain dict (JSON keys)."""
        return {
            "frames": self.frames,
            "limb_direction": self.limb_direction,
            "planted_foot": self.planted_foot,
            "floor": self.floor,
            "self_collision": self.self_collision,
            "smoothness": self.smoothness,
            "target_error": self.target_error,
        }


# ------------------------------------------------------------------ helpers
def _num(x: float | np.floating[Any] | None, digits: int = 2) -> float | None:
    """A finite float rounded to ``digits``, or ``None``."""
    if x is None:
        return None
    f = float(x)
    return round(f, digits) if math.isfinite(f) else None


def _stats(values: FloatArray, digits: int = 2) -> dict[str, float | None]:
    """Mean, p95 and max of a sample (``None`` for an empty one)."""
    if values.size == 0:
        return {"mean": None, "p95": None, "max": None}
    return {
        "mean": _num(values.mean(), digits),
        "p95": _num(np.percentile(values, 95), digits),
        "max": _num(values.max(), digits),
    }


def _side_and_base(name: str) -> tuple[str | None, str]:
    """``("left", "forearm")`` for LeftForeArm, l_forearm, lforearm ..."""
    low = name.lower()
    for side, prefixes in (("left", ("left", "l_", "l.")), ("right", ("right", "r_", "r."))):
        for p in prefixes:
            if low.startswith(p) and len(low) > len(p):
                return side, low[len(p) :]
    if len(low) > 1 and low[0] in "lr" and low[1:] in _ROLES:
        return ("left" if low[0] == "l" else "right"), low[1:]
    return None, low


def body_origins_in_base_frame(robot: Robot, q: ArrayLike) -> FloatArray:
    """Every body origin but the world's ``(B, 3)`` [m] of a free-base pose ``q`` (nq,),
    less the base position and turned by minus the base's heading (its tilt stays in):
    two poses compared so say how the bodies stand, not where the robot stands or faces.
    Leaves ``robot.data`` at ``q``."""
    q = np.asarray(q, dtype=float)
    robot.forward(q)
    R = quat_to_matrix(q[3:7])
    turn = yaw_matrix(-math.atan2(R[1, 0], R[0, 0]))
    return np.asarray((np.array(robot.data.xpos[1:]) - q[:3]) @ turn.T)


def direction_angles(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Angles [deg] between direction vectors ``S + (3,)``; ``NaN`` where one is zero.

    Uses ``atan2(|a × b|, a · b)``, accurate near 0° and 180° alike.
    """
    u = np.asarray(a, dtype=np.float64)
    v = np.asarray(b, dtype=np.float64)
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    dot = np.sum(u * v, axis=-1)
    ang = np.degrees(np.arctan2(cross, dot))
    tiny = (np.linalg.norm(u, axis=-1) < 1e-9) | (np.linalg.norm(v, axis=-1) < 1e-9)
    return np.asarray(np.where(tiny, np.nan, ang), dtype=np.float64)


# ---------------------------------------------------------------- segments
def limb_segments(mapping: RetargetMap, names: Sequence[str]) -> tuple[Segment, ...]:
    """The limb segments a mapping defines, derived from its keypoints.

    Each keypoint's human joint gets a role from its name (shoulder, elbow, wrist, hip,
    knee, ankle, neck; the root keypoint is the root) and a side from its prefix;
    a segment joins the two keypoints with the roles of its ends on one side (trunk:
    the root to the neck). Where two keypoints claim a role, the better-ranked name
    wins, then the one nearer the root (``l_ankle`` before the sole under it).

    Args:
        mapping: the mapping.
        names: the capture's joint names (the keypoints' candidates resolve to them).
    """
    resolved = mapping.resolve(names)
    claims: dict[tuple[str | None, str], tuple[int, int, str]] = {}
    root = mapping.root.name
    claims[(None, "root")] = (0, 0, root)
    for order, kp in enumerate(mapping.keypoints):
        if kp.name == root:
            continue
        best: tuple[str | None, str, int] | None = None
        for cand in kp.human:  # the mapping's candidate order says what the joint is
            side, base = _side_and_base(cand)
            if base in _ROLES:
                role, rank = _ROLES[base]
                best = (side, role, rank)
                break
        if best is None:
            continue
        side, role, rank = best
        key = (side if role != "neck" else None, role)
        if key not in claims or (rank, order) < claims[key][:2]:
            claims[key] = (rank, order, kp.name)
    out = []
    for kind, start, end, sided in _SEGMENTS:
        for side in ("left", "right") if sided else (None,):
            a, b = claims.get((side, start)), claims.get((side, end))
            if a is None or b is None:
                continue
            fa, fb = a[2], b[2]
            ha, hb = resolved[fa], resolved[fb]
            if ha == hb:
                continue
            name = f"{side}_{kind}" if side else kind
            out.append(Segment(name, kind, (ha, hb), (fa, fb)))
    return tuple(out)


# -------------------------------------------------------------- human feet
def _human_leg_length(human: HumanMotion, segments: Sequence[Segment]) -> float:
    """Mean human thigh + shank length over the clip [m] (root to foot as a fallback)."""
    legs = []
    for side in ("left", "right"):
        total = 0.0
        for s in segments:
            if s.name in (f"{side}_thigh", f"{side}_shank"):
                a, b = human.index(s.human[0]), human.index(s.human[1])
                d = human.positions[:, b] - human.positions[:, a]
                total += float(np.linalg.norm(d, axis=-1).mean())
        if total > 0:
            legs.append(total)
    return float(np.mean(legs)) if legs else 0.0


def planted_feet(
    human: HumanMotion,
    mapping: RetargetMap,
    up: ArrayLike,
    *,
    leg_length: float,
    thresholds: QualityThresholds = QualityThresholds(),
) -> NDArray[np.bool_]:
    """``(F, n_feet)`` whether each mapped foot of the human is planted, frame by frame.

    A foot is planted when every human joint its keypoints bind (the ankle, the toe)
    is within ``planted_height · leg_length`` of its own lowest height over the clip
    (the 1st percentile: a stray frame, such as a synthetic T-pose at another height,
    does not move it) and moves slower than ``planted_speed · leg_length`` per second (central
    differences): the whole foot rests, which a robot sole can copy.

    Args:
        human: the clip.
        mapping: the mapping (its ``[[foot]]`` tables name the foot keypoints).
        up: ``(3,)`` the capture's up direction (unit).
        leg_length: the human's leg length [m].
        thresholds: the yardstick's thresholds.
    """
    resolved = mapping.resolve(human.names)
    up_v = np.asarray(up, dtype=np.float64)
    F = human.num_frames
    out = np.zeros((F, len(mapping.feet)), dtype=bool)
    h_tol = thresholds.planted_height * leg_length
    v_tol = thresholds.planted_speed * leg_length
    for i, foot in enumerate(mapping.feet):
        cols = sorted({human.index(resolved[f]) for f in (foot.frame, *foot.points)})
        ok = np.ones(F, dtype=bool)
        for c in cols:
            p = human.positions[:, c]
            h = p @ up_v
            ok &= h <= np.percentile(h, 1.0) + h_tol
            if F > 1:
                v = np.linalg.norm(np.gradient(p, human.frame_time, axis=0), axis=-1)
                ok &= v <= v_tol
        out[:, i] = ok
    return out


# --------------------------------------------------------------- robot soles
class SoleGeometry:
    """The soles of a robot's mapped feet, and the lowest point of each foot.

    A foot's sole point is the mapping's sole keypoint when that is a designated point
    (a sole site, or a point given by an offset on a body); else the point under the foot
    body's collision geometry (the middle of its footprint at its lowest height, in the
    reference pose, carried with the body).
    The foot's lowest point is the lowest point of the collision geoms of the foot body
    and the bodies below it (boxes, spheres, capsules, cylinders, ellipsoids exactly;
    meshes by their vertices), or the sole point where the foot has none.

    Args:
        robot: the robot.
        mapping: the mapping whose ``[[foot]]`` tables name the feet.
        q_ref: the pose that defines a body-frame sole point (default: neutral).
    """

    def __init__(self, robot: Robot, mapping: RetargetMap, *, q_ref: ArrayLike | None = None):
        self.robot = robot
        m = robot.model
        self.sides = tuple(f.side for f in mapping.feet)
        self._geoms: list[NDArray[np.int_]] = []
        self._site: list[int | None] = []
        self._body: list[int] = []
        self._local: list[FloatArray] = []
        self.sources: dict[str, str] = {}
        q0 = robot.q_neutral if q_ref is None else robot.check_q(q_ref)
        robot.forward(q0)
        for foot in mapping.feet:
            kp = mapping.keypoint(foot.frame)
            fr = robot.frame(kp.frame)
            sub = _subtree(m, fr.body_id)
            gids = np.array(
                [
                    g
                    for g in range(m.ngeom)
                    if int(m.geom_bodyid[g]) in sub
                    and (int(m.geom_contype[g]) or int(m.geom_conaffinity[g]))
                    and int(m.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE)
                ],
                dtype=int,
            )
            self._geoms.append(gids)
            self._body.append(fr.body_id)
            self._site.append(fr.id if fr.kind == "site" else None)
            if fr.kind == "site" or kp.offset is not None:  # a designated sole point
                self._local.append(np.zeros(3) if kp.offset is None else np.array(kp.offset))
                where = "site" if fr.kind == "site" else "point on body"
                at = "" if kp.offset is None else f" at {list(kp.offset)}"
                self.sources[foot.side] = f"{where} {kp.frame}{at}"
                continue
            self._local.append(self._footprint_point(fr.body_id, gids))
            self.sources[foot.side] = (
                f"collision geometry of body {kp.frame}" if len(gids) else f"body {kp.frame}"
            )

    def _footprint_point(self, body: int, gids: NDArray[np.int_]) -> FloatArray:
        d = self.robot.data
        if not len(gids):
            return np.zeros(3)
        low = _lowest_z(self.robot.model, d, gids)
        centre = d.geom_xpos[gids].mean(axis=0)
        world = np.array([centre[0], centre[1], float(low.min())])
        R = d.xmat[body].reshape(3, 3)
        return np.asarray(R.T @ (world - d.xpos[body]), dtype=np.float64)

    def sole_points(self) -> FloatArray:
        """``(n_feet, 3)`` sole points at the current ``robot.data`` [m]."""
        d = self.robot.data
        out = np.zeros((len(self._body), 3))
        for i, (site, body, local) in enumerate(
            zip(self._site, self._body, self._local, strict=True)
        ):
            if site is not None:
                out[i] = d.site_xpos[site] + d.site_xmat[site].reshape(3, 3) @ local
            else:
                out[i] = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
        return out

    def lowest_now(self) -> FloatArray:
        """:meth:`lowest` of :meth:`sole_points` at the current ``robot.data`` [m], the
        sole points computed only when a foot has no collision geometry."""
        if not all(len(g) for g in self._geoms):
            return self.lowest(self.sole_points())
        m, d = self.robot.model, self.robot.data
        return np.array([float(_lowest_z(m, d, gids).min()) for gids in self._geoms])

    def lowest(self, soles: FloatArray) -> FloatArray:
        """``(n_feet,)`` lowest height of each foot [m] (``soles`` where no geometry)."""
        out = soles[:, 2].copy()
        for i, gids in enumerate(self._geoms):
            if len(gids):
                out[i] = float(_lowest_z(self.robot.model, self.robot.data, gids).min())
        return out


def _subtree(m: mujoco.MjModel, root: int) -> set[int]:
    out = {root}
    for b in range(root + 1, m.nbody):
        if int(m.body_parentid[b]) in out:
            out.add(b)
    return out


_SPHERE, _CAPSULE, _CYLINDER, _BOX, _ELLIPSOID, _MESH = (
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID),
    int(mujoco.mjtGeom.mjGEOM_MESH),
)


def _lowest_z(m: mujoco.MjModel, d: mujoco.MjData, gids: NDArray[np.int_]) -> FloatArray:
    """Lowest world height of each geom [m] at the current ``d``."""
    out = np.empty(len(gids))
    types, sizes, xpos, xmat = m.geom_type, m.geom_size, d.geom_xpos, d.geom_xmat
    for n, g in enumerate(gids.tolist()):
        t = int(types[g])
        cz = float(xpos[g, 2])
        s0, s1, s2 = sizes[g].tolist()
        rz = xmat[g, 6:9]  # the world z row: z components of the geom's axes
        if t == _SPHERE:
            reach = s0
        elif t == _CAPSULE:
            reach = s0 + abs(float(rz[2])) * s1
        elif t == _CYLINDER:
            z2 = float(rz[2])
            reach = abs(z2) * s1 + s0 * math.sqrt(max(0.0, 1.0 - z2 * z2))
        elif t == _BOX:
            r0, r1, r2 = rz.tolist()
            reach = abs(r0) * s0 + abs(r1) * s1 + abs(r2) * s2
        elif t == _ELLIPSOID:
            reach = float(np.linalg.norm(rz * sizes[g]))
        elif t == _MESH:
            mid = int(m.geom_dataid[g])
            a, k = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            out[n] = cz + float((m.mesh_vert[a : a + k] @ rz).min())
            continue
        else:  # height fields and others: the bounding sphere
            reach = float(m.geom_rbound[g])
        out[n] = cz - reach
    return out


# ------------------------------------------------------------- world frames
def _alignment(
    alignment: Calibration | ArrayLike, human: HumanMotion
) -> tuple[FloatArray, FloatArray]:
    """``(F, 3, 3)`` capture -> robot world rotations and the capture's up direction."""
    from robot_ik.retarget.calibrate import Calibration

    F = human.num_frames
    if isinstance(alignment, Calibration):
        cal = alignment
        if not cal.floating and cal.heading_pairs:  # a fixed base follows the heading
            psi = headings(human.positions @ cal.U.T, cal.heading_pairs)
            A = np.stack([yaw_matrix(-float(p)) @ cal.U for p in psi])
        else:
            A = np.broadcast_to(cal.A, (F, 3, 3))
        return np.asarray(A), np.asarray(cal.U[2])
    M = np.asarray(alignment, dtype=np.float64)
    if M.shape != (3, 3) or not np.all(np.isfinite(M)):
        raise InputError(f"alignment must be a Calibration or a finite 3x3 rotation; got {M.shape}")
    if not np.allclose(M @ M.T, np.eye(3), atol=1e-6) or np.linalg.det(M) < 0:
        raise InputError("alignment must be a proper rotation (orthonormal, det +1)")
    return np.broadcast_to(M, (F, 3, 3)), np.asarray(M[2])


def _robot_frames(
    robot: Robot,
    Q: FloatArray,
    points: Sequence[tuple[str, Sequence[float] | None]],
    soles: SoleGeometry | None,
) -> tuple[FloatArray, FloatArray, FloatArray, list[dict[str, Any]]]:
    """One pass over the clip: positions of the keypoint points (a frame and an
    optional offset in its axes), sole points, lowest foot heights and the
    self-penetrations deeper than the threshold of every frame."""
    F = Q.shape[0]
    fr = [robot.frame(f) for f, _ in points]
    offs = [None if o is None else np.asarray(o, dtype=np.float64) for _, o in points]
    pos = np.zeros((F, len(fr), 3))
    n_feet = 0 if soles is None else len(soles.sides)
    sole_p = np.zeros((F, n_feet, 3))
    low = np.zeros((F, n_feet))
    hits: list[dict[str, Any]] = []
    m, d = robot.model, robot.data
    for i in range(F):
        d.qpos[:] = Q[i]
        mujoco.mj_kinematics(m, d)
        for k, f in enumerate(fr):
            pos[i, k] = d.site_xpos[f.id] if f.kind == "site" else d.xpos[f.id]
            if offs[k] is not None:
                R = (d.site_xmat[f.id] if f.kind == "site" else d.xmat[f.id]).reshape(3, 3)
                pos[i, k] += R @ offs[k]
        if soles is not None and n_feet:
            sole_p[i] = soles.sole_points()
            low[i] = soles.lowest(sole_p[i])
        hits.append(_self_penetrations(m, d))
    return pos, sole_p, low, hits


def _self_penetrations(m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, Any]:
    """``{pair: depth}`` of the current pose's self-contacts deeper than 5 mm, between
    bodies that are neither one rigid body nor parent and child (world excluded)."""
    mujoco.mj_collision(m, d)
    out: dict[str, Any] = {}
    for c in d.contact[: d.ncon]:
        depth = -float(c.dist)
        if depth <= PENETRATION_DEPTH:
            continue
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        w1, w2 = int(m.body_weldid[b1]), int(m.body_weldid[b2])
        if w1 == 0 or w2 == 0 or w1 == w2:
            continue
        p1, p2 = int(m.body_weldid[m.body_parentid[w1]]), int(m.body_weldid[m.body_parentid[w2]])
        if p1 == w2 or p2 == w1:
            continue
        n1 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b1) or str(b1)
        n2 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b2) or str(b2)
        key = " / ".join(sorted((n1, n2)))
        out[key] = max(out.get(key, 0.0), depth)
    return out


# ------------------------------------------------------------------ metrics
def _limb_metrics(
    segments: Sequence[Segment],
    human: HumanMotion,
    A: FloatArray,
    robot_pos: FloatArray,
    frames: Sequence[str],
) -> dict[str, Any]:
    per: dict[str, dict[str, Any]] = {}
    by_kind: dict[str, list[FloatArray]] = {}
    every: list[FloatArray] = []
    for s in segments:
        a, b = human.index(s.human[0]), human.index(s.human[1])
        dh = np.einsum("fij,fj->fi", A, human.positions[:, b] - human.positions[:, a])
        dr = robot_pos[:, frames.index(s.robot[1])] - robot_pos[:, frames.index(s.robot[0])]
        ang = direction_angles(dh, dr)
        ang = ang[np.isfinite(ang)]
        st = _stats(ang)
        per[s.name] = {
            "mean_deg": st["mean"],
            "p95_deg": st["p95"],
            "max_deg": st["max"],
            "human": list(s.human),
            "robot": list(s.robot),
        }
        by_kind.setdefault(s.kind, []).append(ang)
        every.append(ang)
    allv = np.concatenate(every) if every else np.zeros(0)
    st = _stats(allv)
    kinds = {}
    for kind, vals in by_kind.items():
        ks = _stats(np.concatenate(vals))
        kinds[kind] = {"mean_deg": ks["mean"], "p95_deg": ks["p95"]}
    return {"mean_deg": st["mean"], "p95_deg": st["p95"], "kinds": kinds, "segments": per}


def _foot_metrics(
    planted: NDArray[np.bool_],
    sole_p: FloatArray,
    low: FloatArray,
    traj: Trajectory,
    sides: Sequence[str],
    *,
    contacts_recorded: bool,
    thresholds: QualityThresholds,
) -> tuple[dict[str, Any], dict[str, Any]]:
    dt = np.diff(traj.timestamps)
    flag = {"left": int(Flag.CONTACT_LEFT), "right": int(Flag.CONTACT_RIGHT)}
    speeds: list[FloatArray] = []
    held = total = 0
    feet: dict[str, Any] = {}
    for i, side in enumerate(sides):
        pair = planted[1:, i] & planted[:-1, i]
        v = np.linalg.norm(np.diff(sole_p[:, i, :2], axis=0), axis=-1) / dt
        v = v[pair] * 1000.0
        speeds.append(v)
        n_planted = int(planted[:, i].sum())
        h = int(((traj.flags[planted[:, i]] & flag[side]) != 0).sum())
        held, total = held + h, total + n_planted
        feet[side] = {
            "planted_frames": n_planted,
            "mean_mmps": _num(v.mean()) if v.size else None,
            "median_mmps": _num(np.median(v)) if v.size else None,
        }
    v = np.concatenate(speeds) if speeds else np.zeros(0)
    planted_m = {
        "frames": int(planted.any(axis=1).sum()),
        "mean_mmps": _num(v.mean()) if v.size else None,
        "median_mmps": _num(np.median(v)) if v.size else None,
        "held_fraction": _num(held / total, 4) if contacts_recorded and total else None,
        "feet": feet,
    }
    if low.shape[1] == 0:
        floor: dict[str, Any] = {"lowest_sole_mm": None, "frames_below": 0, "frames_floating": 0}
    else:
        floating = (low > thresholds.floating).all(axis=1) & planted.any(axis=1)
        floor = {
            "lowest_sole_mm": _num(low.min() * 1000.0),
            "frames_below": int((low < -thresholds.penetration).any(axis=1).sum()),
            "frames_floating": int(floating.sum()),
        }
    return planted_m, floor


def _collision_metrics(hits: Sequence[dict[str, float]]) -> dict[str, Any]:
    frames = sum(1 for h in hits if h)
    worst, worst_pair = 0.0, None
    count: dict[str, int] = {}
    for h in hits:
        for pair, depth in h.items():
            count[pair] = count.get(pair, 0) + 1
            if depth > worst:
                worst, worst_pair = depth, pair
    top = sorted(count.items(), key=lambda kv: -kv[1])[:8]
    return {
        "frames": frames,
        "worst_depth_mm": _num(worst * 1000.0) if worst_pair else None,
        "worst_pair": worst_pair,
        "pairs": dict(top),
    }


def _smoothness(traj: Trajectory, velocity_limit: float | None, fraction: float) -> dict[str, Any]:
    out: dict[str, Any] = {
        "p99_speed_radps": None,
        "p99_accel_radps2": None,
        "max_speed_radps": None,
        "frames_at_velocity_limit": None,
        "velocity_limit_radps": velocity_limit,
    }
    if traj.num_frames < 2 or traj.q.shape[1] == 0:
        return out
    dt = np.diff(traj.timestamps)[:, None]
    v = np.diff(traj.q, axis=0) / dt
    fastest = np.abs(v).max(axis=1)
    out["p99_speed_radps"] = _num(np.percentile(fastest, 99))
    out["max_speed_radps"] = _num(fastest.max())
    if velocity_limit is not None:
        out["frames_at_velocity_limit"] = int((fastest >= fraction * velocity_limit).sum())
    if traj.num_frames >= 3:
        mid = 0.5 * (dt[1:] + dt[:-1])
        acc = np.abs(np.diff(v, axis=0) / mid).max(axis=1)
        out["p99_accel_radps2"] = _num(np.percentile(acc, 99), 1)
    return out


def _planted_and_floor(
    human: HumanMotion,
    trajectory: Trajectory,
    mapping: RetargetMap,
    segments: Sequence[Segment],
    soles: SoleGeometry | None,
    sole_heights: tuple[FloatArray, FloatArray],
    *,
    up: FloatArray,
    contacts_recorded: bool,
    thresholds: QualityThresholds,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The planted-foot and floor parts of the yardstick from the sole points and
    lowest foot heights ``sole_heights`` (empty parts on a robot without soles)."""
    if soles is None:
        return (
            {"frames": 0, "mean_mmps": None, "median_mmps": None, "held_fraction": None},
            {"lowest_sole_mm": None, "frames_below": 0, "frames_floating": 0},
        )
    sole_p, low = sole_heights
    leg = _human_leg_length(human, segments)
    planted = planted_feet(human, mapping, up, leg_length=leg, thresholds=thresholds)
    planted_m, floor = _foot_metrics(
        planted,
        sole_p,
        low,
        trajectory,
        soles.sides,
        contacts_recorded=contacts_recorded,
        thresholds=thresholds,
    )
    floor["soles"] = dict(soles.sources)
    planted_m["leg_length_m"] = _num(leg, 3)
    return planted_m, floor


def assess(
    human: HumanMotion,
    trajectory: Trajectory,
    robot: Robot,
    mapping: RetargetMap,
    *,
    alignment: Calibration | ArrayLike,
    contacts_recorded: bool = True,
    target_errors: bool = True,
    velocity_limit: float | None = None,
    thresholds: QualityThresholds = QualityThresholds(),
) -> RetargetQuality:
    """Score a retargeted clip with the neutral yardstick (see the module docstring).

    Args:
        human: the clip that was retargeted (unfiltered), frame for frame with the
            trajectory.
        trajectory: the robot's motion; its columns name the robot's joints (others
            stay at the neutral pose) and ``base`` carries a free base's pose.
        robot: the robot model the trajectory plays on (its ``data`` is used).
        mapping: the mapping whose keypoints define the segments and feet.
        alignment: the capture -> robot world rotation the trajectory was made with:
            the :class:`~robot_ik.retarget.calibrate.Calibration` the retargeter used
            (its up axis and heading), or a 3x3 rotation for another tool.
        contacts_recorded: whether the trajectory's flags record held feet (else the
            held fraction is ``None``).
        target_errors: whether ``trajectory.errors`` are IK residuals to targets (else
            the error to the targets is ``None``).
        velocity_limit: the joint speed limit [rad/s] (default: the mapping's).
        thresholds: the yardstick's thresholds.

    Raises:
        InputError: the human clip and the trajectory differ in frame count, or a bad
            alignment.
        UnknownNameError: a trajectory column names a joint the robot lacks.
    """
    F = trajectory.num_frames
    if human.num_frames != F:
        raise InputError(
            f"the human clip has {human.num_frames} frames and the trajectory {F}; "
            "score the clip that was retargeted, frame for frame"
        )
    A, up = _alignment(alignment, human)
    segments = limb_segments(mapping, human.names)
    frames = sorted({f for s in segments for f in s.robot})
    soles = SoleGeometry(robot, mapping) if mapping.feet and robot.has_floating_base else None
    Q = trajectory.configurations(robot)
    points = [(mapping.keypoint(n).frame, mapping.keypoint(n).offset) for n in frames]
    pos, sole_p, low, hits = _robot_frames(robot, Q, points, soles)
    limb = _limb_metrics(segments, human, A, pos, frames)
    planted_m, floor = _planted_and_floor(
        human,
        trajectory,
        mapping,
        segments,
        soles,
        (sole_p, low),
        up=up,
        contacts_recorded=contacts_recorded,
        thresholds=thresholds,
    )
    vlim = mapping.velocity_limit if velocity_limit is None else float(velocity_limit)
    err = trajectory.errors * 1000.0
    return RetargetQuality(
        frames=F,
        limb_direction=limb,
        planted_foot=planted_m,
        floor=floor,
        self_collision=_collision_metrics(hits),
        smoothness=_smoothness(trajectory, vlim, thresholds.velocity_fraction),
        target_error={
            "mean_mm": _num(err.mean()) if target_errors and F else None,
            "max_mm": _num(err.max()) if target_errors and F else None,
        },
    )
