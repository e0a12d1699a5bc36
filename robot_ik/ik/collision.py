"""Self-collision avoidance: a distance task between pairs of collision geoms.

For a pair of geoms ``(a, b)`` MuJoCo's ``mj_geomDistance`` gives the signed distance
``d`` (negative when they penetrate) and the witness points ``p_a``, ``p_b`` on their
surfaces. With ``n`` the unit normal from ``a`` to ``b`` and ``J_a``, ``J_b`` the
Jacobians of the witness points as points of their bodies (``mj_jac``), the distance
moves as ``ḋ = nᵀ (J_b - J_a) q̇`` (Faverjon & Tournassoud 1987; Kanoun, Lamiraux &
Wieber 2011 bound it from below in their velocity damper; here it is a distance task,
so it needs no solver with inequalities).

:class:`CollisionAvoidanceTask` turns the pairs closer than ``margin`` into error rows
of their depth into the margin ``δ_i = margin - d_i``, quadratic over the first
``r = margin / 2`` and linear after it (a Huber-like penalty: the row and its
Jacobian are continuous where a pair enters the margin, so a tracking solve does not
chatter in and out of it)::

    e_i = w δ_i² / (2 r)            ∂e_i/∂q = -(w δ_i / r) nᵢᵀ (J_b - J_a)    (δ_i < r)
    e_i = w (δ_i - r / 2)           ∂e_i/∂q = -w nᵢᵀ (J_b - J_a)              (δ_i ≥ r)

and, once the geoms penetrate (``d_i < 0``), steeper, up to ``penetration_gain`` times
(5 by default) over the first 5 mm of depth, so that no other
task's pull buys a contact;

and rows of zeros for the others, so every least-squares method (``dls``, ``pinv``,
``nullspace``, ``qp``, ``optimize``) pushes the geoms apart only once they come
within the margin and leaves the pose alone otherwise. With a weight well above the
other tasks' the solve stops inside the margin, short of contact: a target that pulls
a geom into another ends with ``0 < d < margin``.

The rows are the ``max_active`` closest pairs of the frame (a fixed size, so the
stacked problem keeps its shape); a bounding-sphere test skips the pairs that are far
apart before any distance is computed.

:func:`default_pairs` picks the pairs that matter: collision geoms of bodies that are
not one rigid body nor parent and child and do not touch in the model's neutral pose
and, by default, are on different limbs (a limb is the chain below a branching body:
each leg, each arm, the trunk).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from robot_ik.errors import InputError, UnknownNameError
from robot_ik.ik import kernel
from robot_ik.ik.tasks import ErrorWriter, JacobianWriter, Task
from robot_ik.robot import Robot

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int_]

__all__ = [
    "CollisionAvoidanceTask",
    "collision_geoms",
    "default_pairs",
    "pair_margins",
    "pairs_between",
]


def collision_geoms(robot: Robot) -> IntArray:
    """Ids of the geoms that take part in collisions (``contype`` or ``conaffinity`` set),
    on bodies other than the world."""
    m = robot.model
    ok = ((m.geom_contype != 0) | (m.geom_conaffinity != 0)) & (m.geom_bodyid != 0)
    return np.flatnonzero(ok)


def _limbs(robot: Robot) -> IntArray:
    """For each body, the first body of its limb: the nearest ancestor-or-self whose
    parent has more than one child body (the world's children count as a branch)."""
    m = robot.model
    parent = np.asarray(m.body_parentid)
    children = np.bincount(parent[1:], minlength=m.nbody)
    limb = np.zeros(m.nbody, dtype=int)
    for b in range(1, m.nbody):  # parents come before children in MuJoCo's order
        p = int(parent[b])
        limb[b] = b if (p == 0 or children[p] > 1) else limb[p]
    return limb


def _distance(robot: Robot, ga: int, gb: int, distmax: float, fromto: FloatArray) -> float:
    return float(mujoco.mj_geomDistance(robot.model, robot.data, ga, gb, distmax, fromto))


def default_pairs(
    robot: Robot, *, clearance: float = 0.005, same_limb: bool = False
) -> list[tuple[int, int]]:
    """Geom pairs worth avoiding: bodies that are not one rigid body nor parent and
    child (MuJoCo's own filter, on welded bodies), farther apart than ``clearance`` [m]
    in the neutral pose.

    Args:
        robot: the robot.
        clearance: pairs closer than this in ``q_neutral`` are left out (they touch by
            design, e.g. a shoulder housing against the torso).
        same_limb: also pairs on one limb (a shank against its thigh when the knee
            folds); by default only bodies on different limbs (the legs against each
            other, an arm against the trunk or a leg).
    """
    m = robot.model
    geoms = collision_geoms(robot)
    limb = _limbs(robot)
    weld = np.asarray(m.body_weldid)
    wparent = weld[np.asarray(m.body_parentid)[weld]]
    robot.forward(robot.q_neutral)
    fromto = np.zeros(6)
    out = []
    for i, ga in enumerate(geoms):
        ba = int(m.geom_bodyid[ga])
        for gb in geoms[i + 1 :]:
            bb = int(m.geom_bodyid[gb])
            wa, wb = weld[ba], weld[bb]
            if wa == wb or wparent[wa] == wb or wparent[wb] == wa:
                continue
            if not same_limb and limb[ba] == limb[bb]:
                continue
            if _distance(robot, int(ga), int(gb), clearance, fromto) < clearance:
                continue
            out.append((int(ga), int(gb)))
    return out


def pairs_between(
    robot: Robot, groups: Iterable[tuple[Sequence[str], Sequence[str]]]
) -> list[tuple[int, int]]:
    """The collision-geom pairs between two groups of bodies, by body name.

    Args:
        robot: the robot.
        groups: ``(bodies_a, bodies_b)`` pairs of body-name lists.

    Raises:
        UnknownNameError: a body the model lacks (lists the bodies).
    """
    m = robot.model
    names = [m.body(b).name for b in range(m.nbody)]
    geoms = collision_geoms(robot)
    by_body: dict[int, list[int]] = {}
    for g in geoms:
        by_body.setdefault(int(m.geom_bodyid[g]), []).append(int(g))
    out: set[tuple[int, int]] = set()
    for side_a, side_b in groups:
        ids = []
        for side in (side_a, side_b):
            for n in side:
                if n not in names:
                    raise UnknownNameError("body", n, names)
            ids.append([names.index(n) for n in side])
        for ba in ids[0]:
            for bb in ids[1]:
                for ga in by_body.get(ba, []):
                    for gb in by_body.get(bb, []):
                        if ga != gb:
                            out.add((min(ga, gb), max(ga, gb)))
    return sorted(out)


def pair_margins(
    robot: Robot, pairs: Sequence[tuple[int, int]], *, margin: float, floor: float = 0.002
) -> FloatArray:
    """A margin per pair [m]: ``margin``, or half the pair's distance in the neutral
    pose where that is smaller (never less than ``floor``), so the avoidance never asks
    two geoms for more room than the model gives them at rest (a hip beside the
    other hip, a shoulder housing beside the torso)."""
    robot.forward(robot.q_neutral)
    ft = np.zeros(6)
    d0 = np.array([_distance(robot, a, b, 2.0 * margin, ft) for a, b in pairs])
    return np.clip(0.5 * d0, floor, margin)


class CollisionAvoidanceTask(Task):
    """Keep pairs of collision geoms at least ``margin`` apart (see the module doc).

    Args:
        pairs: ``(geom_a, geom_b)`` id pairs, e.g. from :func:`default_pairs`.
        margin: the distance below which a pair is pushed apart [m]; one for all pairs
            or one per pair (see :func:`pair_margins`).
        weight: row weight (≥ 0); well above the other tasks' for a hard stop.
        max_active: rows: the closest pairs inside the margin, up to this many.
        groups: a group index (0, 1, ...) per pair (default all 0): the rows of the
            pairs of group ``g`` take their column factors from row ``g`` of a 2-D
            :attr:`column_scale`.
        penetration_gain: slope of a row once its geoms penetrate, relative to its
            slope inside the margin (≥ 1); one for all pairs or one per pair. Steeper
            stops a contact harder, but a solver step that overshoots into contact is
            then more often refused.

    Attributes:
        column_scale: ``(nv,)`` factors in [0, 1] on the rows' Jacobian columns,
            ``(n_groups, nv)`` factors per group of pairs, or ``None`` (all 1): a
            caller lowers them to keep a held foot's leg or a free base out of the
            avoidance, so that the other limbs make the room (ramping them over a few
            frames keeps the motion smooth); per group, e.g. to let the legs and the
            base part two legs whose feet are both held, while the arms' rows leave
            them alone.

    Raises:
        InputError: an empty pair list, a bad margin, ``max_active``, ``groups`` or
            ``penetration_gain``.
    """

    def __init__(
        self,
        pairs: Sequence[tuple[int, int]],
        *,
        margin: float | Sequence[float] | FloatArray = 0.01,
        weight: float = 10.0,
        max_active: int = 6,
        groups: Sequence[int] | None = None,
        penetration_gain: float | Sequence[float] | FloatArray = 5.0,
    ) -> None:
        if not pairs:
            raise InputError("a collision task needs at least one geom pair")
        margins = np.broadcast_to(np.asarray(margin, dtype=float), (len(pairs),)).copy()
        if not (np.all(np.isfinite(margins)) and np.all(margins > 0)):
            raise InputError(f"margin must be > 0 [m], got {margin!r}")
        if not (math.isfinite(weight) and weight >= 0):
            raise InputError(f"weight must be a finite number >= 0, got {weight!r}")
        if max_active < 1:
            raise InputError(f"max_active must be >= 1, got {max_active!r}")
        self.pairs = np.array(pairs, dtype=int).reshape(-1, 2)
        grp = np.zeros(len(self.pairs), dtype=int) if groups is None else np.asarray(groups)
        if grp.shape != (len(self.pairs),) or grp.dtype.kind not in "iu" or (grp < 0).any():
            raise InputError(
                f"groups must be {len(self.pairs)} integers >= 0 (one per pair); got {groups!r}"
            )
        self.groups = grp.astype(int)
        gains = np.broadcast_to(np.asarray(penetration_gain, dtype=float), (len(pairs),)).copy()
        if not (np.all(np.isfinite(gains)) and np.all(gains >= 1.0)):
            raise InputError(f"penetration_gain must be >= 1, got {penetration_gain!r}")
        self.penetration_gains = gains
        self.margins = margins
        self.margin = float(margins.max())
        self.weight = float(weight)
        self.max_active = int(max_active)
        self.frame = None
        self._candidates: IntArray | None = None
        self._pair_list: list[tuple[int, int]] = [(int(a), int(b)) for a, b in self.pairs]
        self._pair_array = np.ascontiguousarray(self.pairs, dtype=np.int64)
        self._all_pairs: tuple[IntArray, IntArray, FloatArray] | None = None
        self.column_scale: FloatArray | None = None

    @property
    def dim(self) -> int:
        return self.max_active

    def bind(self, robot: Robot) -> None:
        if self.pairs.min() < 0 or self.pairs.max() >= robot.model.ngeom:
            raise InputError(
                f"collision pair geom ids must be in 0..{robot.model.ngeom - 1}; "
                f"got {self.pairs.min()}..{self.pairs.max()}"
            )
        self._all_pairs = None  # the bounding radii are the model's: read them again

    def dofs(self, robot: Robot) -> set[int]:
        """The dofs that move any geom of the pairs."""
        out: set[int] = set()
        for g in np.unique(self.pairs):
            b = int(robot.model.geom_bodyid[g])
            name = robot.model.body(b).name
            out |= set(robot.frame_dofs(name)) if name else set()
        return out

    def distances(self, robot: Robot) -> tuple[FloatArray, FloatArray]:
        """Signed distances [m] of every pair at the current ``robot.data`` (capped at
        ``margin``) and the witness points ``(P, 6)`` from geom a to geom b."""
        d = np.full(len(self.pairs), self.margin)
        ft = np.zeros((len(self.pairs), 6))
        for i in self._near(robot):
            ga, gb = self.pairs[i]
            d[i] = _distance(robot, int(ga), int(gb), self.margin, ft[i])
        return d, ft

    def select(self, robot: Robot, *, reach: float = 0.03) -> int:
        """Keep, for the next solves, only the pairs closer than ``margin + reach`` [m]
        at the current ``robot.data`` (a tracking loop calls this once per frame, with
        ``reach`` the most a geom moves in a frame); returns how many were kept.
        Until it is called every pair is checked."""
        self._candidates = None
        within = self.margin + reach
        near = np.asarray(self._near(robot, within), dtype=np.int64)
        m, data = robot.model, robot.data
        ft = np.zeros(6)
        geom_distance, pairs = mujoco.mj_geomDistance, self._pair_list
        # Pairs whose bounding boxes are farther apart need no distance query.
        apart = np.zeros(len(near), dtype=np.bool_)
        reach_of = np.full(len(self.pairs), within)
        kernel.boxes_apart(data.geom_xpos, data.geom_xmat, m.geom_aabb, self._pair_array, near,
                           reach_of, apart)  # fmt: skip
        keep = []
        for i, out in zip(near.tolist(), apart.tolist(), strict=True):
            if out:
                continue
            ga, gb = pairs[i]
            if geom_distance(m, data, ga, gb, within, ft) < within:
                keep.append(i)
        self._candidates = np.array(keep, dtype=int)
        return len(keep)

    def _near(self, robot: Robot, within: float | None = None) -> IntArray:
        """Pairs whose bounding spheres come within the margin (the broad phase), among
        the selected candidates (:meth:`select`)."""
        idx = self._candidates
        if idx is not None:
            if not len(idx):
                return idx
            return idx[self._sphere_test(robot, within, self.pairs[idx])]
        return np.flatnonzero(self._sphere_test(robot, within, None))

    def _sphere_test(
        self, robot: Robot, within: float | None, pairs: IntArray | None
    ) -> NDArray[np.bool_]:
        """Whether the bounding spheres of each pair (all pairs with ``pairs`` None) are
        less than ``within`` [m] (default the margin) apart: the centres' squared
        distance against ``(within + r_a + r_b)²``."""
        w = self.margin if within is None else within
        if pairs is None:  # all pairs: the index arrays and radii sums are kept
            if self._all_pairs is None:
                a, b = self.pairs[:, 0].copy(), self.pairs[:, 1].copy()
                self._all_pairs = (a, b, robot.model.geom_rbound[a] + robot.model.geom_rbound[b])
            a, b, rsum = self._all_pairs
        else:
            a, b = pairs[:, 0], pairs[:, 1]
            rsum = robot.model.geom_rbound[a] + robot.model.geom_rbound[b]
        xpos = robot.data.geom_xpos
        d = xpos[a] - xpos[b]
        reach = rsum + w
        return np.einsum("ij,ij->i", d, d) < reach * reach

    def write_error(self, robot: Robot, e: FloatArray) -> tuple[float, float]:
        return self.error_writer(robot, e)()

    def write_jacobian(self, robot: Robot, J: FloatArray) -> None:
        self.jacobian_writer(robot, J)()

    def error_writer(self, robot: Robot, e: FloatArray) -> ErrorWriter:
        """The rows' values: the distances of the near pairs (kept, with each row's
        slope, for :meth:`jacobian_writer` at the same ``q``)."""
        sc = self._scratch_for(robot)
        m, data = robot.model, robot.data
        pairs, margins, gains, ft = sc.pairs, sc.margins, sc.gains, sc.ft_rows
        k, hits, slopes = self.max_active, sc.hits, sc.slopes
        geom_distance, apart = mujoco.mj_geomDistance, kernel.boxes_apart
        pair_array = np.ascontiguousarray(self.pairs, dtype=np.int64)
        margin_array, aabb = np.asarray(self.margins, dtype=np.float64), m.geom_aabb
        far = np.zeros(len(self.pairs), dtype=np.bool_)

        def write() -> tuple[float, float]:
            w = self.weight  # read live: a new weight needs no new writer
            e[:] = 0.0
            found = []
            near = self._candidates if self._candidates is not None else self._near(robot)
            # Pairs whose bounding boxes are a margin apart need no distance query.
            skip = far[: len(near)]
            apart(data.geom_xpos, data.geom_xmat, aabb, pair_array, near, margin_array, skip)
            for i, out in zip(near.tolist(), skip.tolist(), strict=True):
                if out:
                    continue
                ga, gb = pairs[i]
                margin = margins[i]
                dist = geom_distance(m, data, ga, gb, margin, ft[i])
                if dist < margin:
                    found.append((dist, i))
            found.sort()  # the closest (the penetrating) pairs first
            hits[:] = found[:k]
            for r, (dist, i) in enumerate(hits):
                margin = margins[i]
                ramp = 0.5 * margin
                depth = margin - dist
                if depth < ramp:  # the quadratic start: a continuous Jacobian at the margin
                    e[r] = w * depth * depth / (2.0 * ramp)
                    slopes[r] = -w * depth / ramp
                elif dist >= 0.0:
                    e[r] = w * (depth - 0.5 * ramp)
                    slopes[r] = -w
                else:  # penetrating: steeper, so that no other task buys a contact
                    e[r], slopes[r] = _penetrating_row(w, margin - 0.5 * ramp, -dist, gains[i])
            return 0.0, 0.0

        return write

    def jacobian_writer(self, robot: Robot, J: FloatArray) -> JacobianWriter:
        """The rows' Jacobians at the witness points of the last :meth:`error_writer`
        (one compiled call: :func:`robot_ik.ik.kernel.distance_rows`)."""
        sc = self._scratch_for(robot)
        m, data = robot.model, robot.data
        groups, ft, hits, slopes = sc.groups, sc.ft, sc.hits, sc.slopes
        k, nv = self.max_active, robot.nv
        JW = np.zeros((k, 6, nv))  # per row: J_a (rows 0-2) and J_b (3-5) at the witnesses
        idx, dist = np.zeros(k, dtype=np.int64), np.zeros(k)
        row_groups, slope_rows = np.zeros(k, dtype=np.int64), np.zeros(k)
        ones = np.ones((1, nv))
        pairs = np.ascontiguousarray(self.pairs, dtype=np.int64)
        pair_bodies = np.asarray(m.geom_bodyid, dtype=np.int64)[pairs]
        jac = (data.cdof, data.subtree_com, np.asarray(m.body_rootid, np.int64), robot.dof_chains)
        rows = kernel.distance_rows

        def write() -> None:
            h = len(hits)
            cs = self.column_scale
            per_group = cs is not None and cs.ndim == 2
            for r, (d, i) in enumerate(hits):
                idx[r], dist[r], slope_rows[r] = i, d, slopes[r]
                row_groups[r] = groups[i] if per_group else 0
            scale = ones if cs is None else (cs if per_group else cs.reshape(1, -1))
            rows(jac, pair_bodies, ft, pairs, idx[:h], dist, slope_rows, data.geom_xpos, scale,
                 row_groups, JW, J)  # fmt: skip

        return write

    def _scratch_for(self, robot: Robot) -> _Scratch:
        """The lists and buffers the two writers share for ``robot`` (made on first use)."""
        return self.scratch_for(robot, lambda: _Scratch(robot, self))


class _Scratch:
    """What a collision task's two writers share for one robot: the pairs as lists,
    the witness points of every pair, and the rows of the last error (``hits``: the
    distance and pair of each row; ``slopes``: each row's ``de/dd``)."""

    def __init__(self, robot: Robot, task: CollisionAvoidanceTask) -> None:
        self.robot = robot
        self.pairs = task.pairs.tolist()
        self.margins = task.margins.tolist()
        self.groups = task.groups.tolist()
        self.gains = task.penetration_gains.tolist()
        self.ft = np.zeros((len(self.pairs), 6))
        self.ft_rows = list(self.ft)  # views of its rows, for a query to write into
        self.hits: list[tuple[float, int]] = []
        self.slopes = [0.0] * task.max_active


_PENETRATION_RAMP = 0.005  # [m] a row's slope rises to penetration_gain over this depth


def _penetrating_row(w: float, at_contact: float, p: float, gain: float) -> tuple[float, float]:
    """Row value and slope ``de/dd`` at penetration depth ``p > 0`` [m] of a row worth
    ``at_contact`` (unweighted) at contact: the slope rises from 1 to ``gain`` over
    the first ``_PENETRATION_RAMP`` of depth (quadratic, so the Jacobian is continuous
    at contact and a solver step that overshoots a little into it is not refused),
    then stays at ``gain``."""
    r = _PENETRATION_RAMP
    k = gain - 1.0
    if p < r:
        return w * (at_contact + p + k * p * p / (2.0 * r)), -w * (1.0 + k * p / r)
    return w * (at_contact + p + k * (p - 0.5 * r)), -w * gain
