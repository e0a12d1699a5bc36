"""Balance-aware retargeting: the retargeter's CoM and ZMP limits.

``balance="com"``: after each frame's IK, the centre of mass is kept a margin inside the
support polygon of the feet on the floor (the convex hull of their sole geoms), by the
constrained step of :func:`robot_ik.ik.balance.balance_step`, linearized and repeated up to
three times. The polygon is the hull of the sole corners within 1 cm of the lowest one (a
flat foot gives its sole, a foot on its toe its front edge); when even the lowest corner is
more than 2 cm up (flight), the frame is left as it is. The support is read from the pose,
not from the retargeter's contact states: those say which feet are pinned, and a foot that
is not pinned may still carry the robot.

``balance="zmp"`` (offline only: it needs the whole clip): a first plain pass gives the
clip's centre-of-mass path and support polygons; its cart-table ZMP is projected into each
frame's polygon (minus the margin) and the preview controller of Kajita et al. 2003
(:class:`robot_ik.physics.zmp.PreviewController`) turns that ZMP reference into a CoM path;
the second pass keeps the CoM within a few millimetres of that path.

Either way the step's price per dof is low on the free base, middling on the legs (the dofs
that move the feet) and high elsewhere: the root and hips move first, the limbs last.

Two things make the limited pose one that the servos can really hold:

* the CoM that is limited is that of the pose the servos sag to under the robot's weight
  (:func:`robot_ik.ik.balance.static_sag`, with each servo's position gain from the bundled
  servo map, :func:`robot_ik.physics.scene.servo_stiffness`), not of the commanded pose: a
  trunk leaning forward bends soft hip and ankle servos further forward, and a CoM that is
  inside the toes as commanded can be over them as held;
* a foot that the retargeter holds on the floor (``planted``) is laid flat: its sole's normal
  is the floor's (two weighted rows of the same step, yaw free), so it carries the robot on
  its whole sole, not on an edge.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from robot_ik.errors import InputError
from robot_ik.ik.balance import (
    SupportPolygon,
    balance_step,
    center_of_mass,
    com_rows,
    foot_corners,
    sole_footprint,
    sole_geom,
    sole_tilt_rows,
    static_sag,
)
from robot_ik.robot import Robot

if TYPE_CHECKING:
    from robot_ik.ik.problem import IKProblem
    from robot_ik.mocap.motion import Motion
    from robot_ik.retarget.human import HumanMotion
    from robot_ik.retarget.mapping import RetargetMap
    from robot_ik.retarget.retargeter import Retargeter

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BalanceMode = Literal["com", "zmp"]
BALANCE_MODES = ("com", "zmp")
SUPPORT_BAND = 0.01  # [m] sole corners this close to the lowest one touch the floor
FLIGHT_HEIGHT = 0.02  # [m] the lowest foot above this: no support
FLAT_TOL = 0.0087  # sin(0.5°): a planted sole tilted less than this is flat
STEPS = 8  # linearized steps per frame at most (a 16° tilted planted sole needs 6-8)
MAX_STEP = 0.1  # [rad, m] per dof and step
# Weight of the CoM rows that no step in the bounds can meet [1/m]: a centimetre of CoM
# weighs three of the feet's pins (weight 10); at 100 the reach step bought a centimetre of
# CoM with a planted foot 1.2-1.6 cm off its pin (op3, ankle pitch 0.125, roll -0.125).
REACH_WEIGHT = 30.0
FLAT_WEIGHT = 10.0  # weight of a planted sole's tilt rows (the feet's position tasks: 10)

__all__ = ["BALANCE_MODES", "BalanceHook", "BalanceMode"]


class BalanceHook:
    """The CoM / ZMP limit of one retargeter (see the module docstring).

    Args:
        robot: the retargeter's robot (floating base, with feet in the mapping).
        mapping: the mapping (its feet give the support polygon).
        mode: ``"com"`` or ``"zmp"``.
        margin: how far inside the polygon the CoM (or the ZMP reference) stays [m].
        track: half-width of the box around the planned CoM path (``zmp``) [m].
        compliance: limit the CoM of the pose the servos sag to under the robot's weight
            (:func:`robot_ik.ik.balance.static_sag`, gains from the bundled servo map),
            not of the commanded pose; a robot without a servo map is rigid.
        flat_feet: hold each planted sole flat on the floor (yaw free).

    Raises:
        InputError: an unknown mode, or a robot / mapping without a free base or feet.
    """

    def __init__(
        self,
        robot: Robot,
        mapping: RetargetMap,
        mode: str,
        *,
        margin: float = 0.01,
        track: float = 0.004,
        compliance: bool = True,
        flat_feet: bool = True,
    ) -> None:
        if mode not in BALANCE_MODES:
            raise InputError(f"unknown balance {mode!r}; balances: {', '.join(BALANCE_MODES)}")
        if not robot.has_floating_base or not mapping.feet:
            raise InputError(
                f"balance needs a floating base and feet in the mapping; {robot.name!r} with "
                f"{mapping.path} has {'no feet' if not mapping.feet else 'a fixed base'}"
            )
        self.robot, self.mode = robot, mode
        self.margin, self.track = float(margin), float(track)
        self.feet = [robot.frame(f.frame).body_id for f in mapping.feet]
        self.soles = [sole_geom(robot, b) for b in self.feet]
        self.flat_feet = bool(flat_feet)
        self.stiffness: FloatArray | None = None
        if compliance:
            from robot_ik.physics.scene import servo_stiffness

            k = servo_stiffness(robot)
            self.stiffness = k if np.isfinite(k).any() else None
        cost = np.ones(robot.nv)
        for f in mapping.feet:
            cost[list(robot.frame_dofs(f.frame))] = 1e-2
        free = [jt for jt in robot.joints if jt.type == "free"]
        cost[free[0].dof_adr : free[0].dof_adr + 6] = 1e-3
        self.cost = cost
        self._scalar = [jt for jt in robot.joints if jt.type in ("hinge", "slide")]
        self.reference: FloatArray | None = None
        self._k = 0

    @property
    def needs_plan(self) -> bool:
        """Whether :meth:`plan` must run before the clip (``zmp``)."""
        return self.mode == "zmp"

    def reset(self) -> None:
        """Start again at the clip's first frame."""
        self._k = 0

    def polygon(self) -> SupportPolygon | None:
        """Support polygon of the feet on the floor at the robot's current pose (``robot.data``);
        None in flight.

        The hull of the sole corners within :data:`SUPPORT_BAND` of the lowest one: a flat
        foot gives its whole sole, a foot on its toe only its front edge. If those corners
        are on one line, the lowest foot's whole sole.
        """
        return self.support()[0]

    def support(self) -> tuple[SupportPolygon | None, list[int]]:
        """:meth:`polygon` and the sole geoms of the feet that make it (empty in flight)."""
        corners = [foot_corners(self.robot, [b]) for b in self.feet]
        low = [float(c[:, 2].min()) for c in corners]
        floor = min(low)
        if floor > FLIGHT_HEIGHT:
            return None, []
        on = [i for i, z in enumerate(low) if z <= floor + SUPPORT_BAND]
        pts = np.vstack(corners)
        touching = pts[pts[:, 2] <= floor + SUPPORT_BAND, :2]
        soles = [self.soles[i] for i in on]
        try:
            return SupportPolygon.hull(touching), soles
        except InputError:
            i = int(np.argmin(low))
            return SupportPolygon.hull(corners[i][:, :2]), [self.soles[i]]

    def sag_shift(self, q: FloatArray, soles: list[int]) -> FloatArray:
        """How far ``(2,)`` [m] the servos' sag moves the CoM at ``q`` on ``soles``
        (zero for a rigid robot); leaves ``robot.data`` at ``q``."""
        if self.stiffness is None or not soles:
            return np.zeros(2)
        robot = self.robot
        qs = static_sag(robot, q, stiffness=self.stiffness, support=soles)
        shift = center_of_mass(robot, qs)[0][:2] - center_of_mass(robot, q)[0][:2]
        return np.asarray(shift, dtype=float)

    # ------------------------------------------------------------------ per frame
    def apply(
        self,
        problem: IKProblem,
        q: FloatArray,
        *,
        q_prev: FloatArray | None,
        speed_box: FloatArray | float | None,
        planted: Sequence[bool] | None = None,
    ) -> FloatArray:
        """Move ``q`` so that its CoM satisfies this frame's limit and the planted soles lie
        flat; returns the new ``q``.

        Args:
            problem: the frame's IK problem (targets set).
            q: the frame's IK solution (nq,).
            q_prev: the previous frame's ``q`` (for the speed box), None on the first frame.
            speed_box: per scalar joint (or one) bound on ``|q - q_prev|`` [rad], or None.
            planted: per mapped foot, whether the retargeter holds it on the floor (those
                soles are kept flat); None for none.
        """
        k, self._k = self._k, self._k + 1
        robot = self.robot
        robot.forward(q)
        flat = [self.soles[i] for i, p in enumerate(planted or ()) if p and self.flat_feet]
        poly, soles = self.support()
        soles = sorted(set(soles) | set(flat))  # a planted sole carries once laid flat
        margin = self.margin
        if self.mode == "zmp":
            if self.reference is None:
                raise InputError(
                    "balance 'zmp' needs the whole clip (Retargeter.run); live frames "
                    "support balance 'com'"
                )
            ref = self.reference[min(k, len(self.reference) - 1)]
            poly = None if poly is None else SupportPolygon.box(ref, self.track)
            margin = 0.0
        if poly is None and not flat:
            return q
        lo_q, hi_q = self._bounds(q_prev, speed_box)
        shift = np.zeros(2)
        for it in range(STEPS + 1):
            if poly is not None and it <= 1:  # at the IK's pose and once the soles are flat
                shift = self.sag_shift(q, soles)
            A, b = self._com_rows(q, poly, shift, margin)
            e_f, J_f = self._flat_rows(flat)
            met = float(b.min(initial=0.0)) >= -1e-5
            if it == STEPS or (met and float(np.abs(e_f).max(initial=0.0)) < FLAT_TOL):
                break  # met, or out of steps (the last step's result is not stepped on)
            e, J = problem.evaluate(q)
            if len(e_f):
                e, J = np.concatenate([e, FLAT_WEIGHT * e_f]), np.vstack([J, FLAT_WEIGHT * J_f])
            lower, upper = self._step_bounds(q, lo_q, hi_q)
            dq = balance_step(J, e, A, b, lower=lower, upper=upper, cost=self.cost)
            if len(b) and float((A @ dq - b).max()) > 1e-4:
                dq = self._closest_step(J, e, A, b, lower, upper)
                moved = self._backtrack(problem, q, dq, (poly, shift, margin), flat, merit=(e, b))
                if moved is q:
                    break  # no step lowers the merit: as close as it gets
                q = moved
                continue
            q = robot.clip_to_limits(robot.integrate(q, dq))
        robot.forward(q)
        return q

    def _closest_step(
        self,
        J: FloatArray,
        e: FloatArray,
        A: FloatArray,
        b: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
    ) -> FloatArray:
        """When no step inside the joint and speed bounds reaches the polygon (a foot lifts
        and the support shrinks to the other one in a frame), the step that brings the CoM
        as far in as the bounds allow: the violated rows become heavily weighted
        least-squares rows (:data:`REACH_WEIGHT`)."""
        out = b < 0.0
        Jr = np.vstack([J, REACH_WEIGHT * A[out]])
        er = np.concatenate([e, -REACH_WEIGHT * b[out]])
        empty = np.zeros((0, J.shape[1]))
        return balance_step(Jr, er, empty, np.zeros(0), lower=lower, upper=upper, cost=self.cost)

    def _backtrack(
        self,
        problem: IKProblem,
        q: FloatArray,
        dq: FloatArray,
        com: tuple[SupportPolygon | None, FloatArray, float],
        flat: list[int],
        *,
        merit: tuple[FloatArray, FloatArray],
    ) -> FloatArray:
        """``q ⊕ t·dq`` for the longest ``t`` in 1, ½, ¼, ... that lowers the merit
        ``‖e‖² + ‖CoM violation · REACH_WEIGHT‖²`` of :meth:`_closest_step`'s problem (its
        rows are linear only near ``q``: a full step can overshoot the polygon and tip the
        planted soles, and the next closest step then swings back) and leaves every planted
        sole flat (tilted at most :data:`FLAT_TOL`, or no more than it was at ``q``): the
        merit alone trades a centimetre of CoM for a tilted sole, since the CoM rows weigh
        more than the tilt rows. ``q`` itself when no step does both."""
        robot = self.robot

        def value(e: FloatArray, b: FloatArray) -> float:
            v = np.minimum(b, 0.0)
            return float(e @ e) + REACH_WEIGHT**2 * float(v @ v)

        best = value(*merit)
        robot.forward(q)
        tilt_limit = max(FLAT_TOL, _max_tilt(self._flat_rows(flat)[0]))
        t = 1.0
        for _ in range(6):
            trial = robot.clip_to_limits(robot.integrate(q, t * dq))
            _A, b = self._com_rows(trial, *com)
            e_f, _J = self._flat_rows(flat)
            e, _ = problem.evaluate(trial)
            flat_kept = _max_tilt(e_f) <= tilt_limit
            if flat_kept and value(np.concatenate([e, FLAT_WEIGHT * e_f]), b) < best:
                return trial
            t *= 0.5
        return q

    def _com_rows(
        self, q: FloatArray, poly: SupportPolygon | None, shift: FloatArray, margin: float
    ) -> tuple[FloatArray, FloatArray]:
        """The CoM rows at ``q`` for ``poly`` moved by ``-shift`` (the servos' sag of the
        CoM [m]); leaves ``robot.data`` at ``q``."""
        if poly is None:
            self.robot.forward(q)
            return np.zeros((0, self.robot.nv)), np.zeros(0)
        moved = SupportPolygon(
            poly.normals, poly.offsets - poly.normals @ shift, poly.vertices - shift
        )
        A, b, _c = com_rows(self.robot, q, moved, margin=margin)
        return A, b

    def _flat_rows(self, soles: list[int]) -> tuple[FloatArray, FloatArray]:
        """The tilt rows of the planted ``soles`` at the pose of ``robot.data``."""
        if not soles:
            return np.zeros(0), np.zeros((0, self.robot.nv))
        rows = [sole_tilt_rows(self.robot, g) for g in soles]
        return np.concatenate([e for e, _ in rows]), np.vstack([J for _, J in rows])

    def _bounds(
        self, q_prev: FloatArray | None, box: FloatArray | float | None
    ) -> tuple[FloatArray, FloatArray]:
        r = self.robot
        lo, hi = r.lower.copy(), r.upper.copy()
        if q_prev is not None and box is not None:
            adr = np.array([jt.qpos_adr for jt in self._scalar], dtype=int)
            lo[adr] = np.maximum(lo[adr], q_prev[adr] - box)
            hi[adr] = np.minimum(hi[adr], q_prev[adr] + box)
        return lo, hi

    def _step_bounds(
        self, q: FloatArray, lo_q: FloatArray, hi_q: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Bounds on one step [rad, m]: the joint and speed box, and :data:`MAX_STEP` on
        every dof (the rows are linearized: a longer step overshoots)."""
        n = self.robot.nv
        lower, upper = np.full(n, -MAX_STEP), np.full(n, MAX_STEP)
        for jt in self._scalar:
            a, d = jt.qpos_adr, jt.dof_adr
            lower[d] = min(0.0, max(lo_q[a] - q[a], -MAX_STEP))
            upper[d] = max(0.0, min(hi_q[a] - q[a], MAX_STEP))
        return lower, upper

    def _planted_polygon(self, planted: Sequence[bool]) -> SupportPolygon | None:
        """The footprint of the planted soles at the pose of ``robot.data`` (None if none is):
        the ZMP plan's support, from the contact schedule rather than from which corners are
        low, so that the ZMP is on the stance foot from the frame the other one lifts."""
        soles = [g for g, p in zip(self.soles, planted, strict=False) if p]
        if not soles:
            return None
        pts = np.vstack([sole_footprint(self.robot, g) for g in soles])
        try:
            return SupportPolygon.hull(pts)
        except InputError:
            return None

    # ------------------------------------------------------------------ offline plan
    def plan(self, retargeter: Retargeter, motion: Motion | HumanMotion) -> None:
        """``zmp``: a plain pass of ``retargeter`` over ``motion``, then the preview-planned
        CoM path (:attr:`reference`, ``(F, 2)`` [m])."""
        from robot_ik.physics.zmp import PreviewController, cart_table_zmp

        with retargeter.without_balance():
            plain = retargeter.run(motion)
        robot = self.robot
        Q = plain.trajectory.configurations(robot)
        t = np.asarray(plain.trajectory.timestamps)
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / 120.0
        com = np.array([center_of_mass(robot, q)[0] for q in Q])
        z_c = float(np.mean(com[:, 2]))
        p = cart_table_zmp(com[:, :2], dt, z_c)
        ref = p.copy()
        last: SupportPolygon | None = None
        for i, q in enumerate(Q):
            robot.forward(q)
            poly = self._planted_polygon(plain.contacts[i]) or self.polygon() or last
            if poly is not None:
                ref[i] = poly.project(p[i], margin=self.margin)
                last = poly
        ctrl = PreviewController.design(dt, z_c)
        planned, _ = ctrl.track(ref, x0=com[0, :2])
        log.info(
            "zmp plan: %d frames, CoM height %.3f m, ZMP moved by up to %.1f mm",
            len(Q),
            z_c,
            1000 * float(np.abs(ref - p).max(initial=0.0)),
        )
        self.reference = planned


def _max_tilt(e_flat: FloatArray) -> float:
    """The largest tilt [sin] among the planted soles' tilt rows (two per sole)."""
    return float(np.hypot(e_flat[0::2], e_flat[1::2]).max(initial=0.0))
