"""The kinematic model of a robot: an MJCF file compiled by MuJoCo.

:class:`Robot` wraps an ``MjModel`` and one ``MjData`` and offers what the IK
solvers, the retargeter and the tools need: a joint table, named frames
(sites and bodies), forward kinematics, world-aligned Jacobians, and the
configuration-space operations ``integrate`` / ``difference`` that handle
free and ball joints, where the number of position coordinates ``nq`` differs
from the number of velocity coordinates ``nv``.

Conventions:
    * ``q`` is an ``(nq,)`` array of MuJoCo position coordinates: [rad] for
      hinges, [m] for slides, position [m] then unit quaternion (w, x, y, z)
      for a free joint, a unit quaternion for a ball joint.
    * ``dq`` is an ``(nv,)`` tangent vector (MuJoCo's velocity coordinates).
    * Positions are in the world frame [m]; quaternions are (w, x, y, z).
    * ``jacobian`` rows are linear (3) then angular (3) velocity in the world
      frame, for the frame's origin: ``[v; ω] = J(q) dq``.

A ``Robot`` holds one ``MjData`` (and scratch buffers) and is not thread-safe; use
:meth:`copy` for another thread.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from robot_ik.errors import InputError, ModelError, UnknownNameError

log = logging.getLogger(__name__)

JointType = Literal["free", "ball", "slide", "hinge"]
FrameKind = Literal["site", "body"]

_JOINT_TYPES: dict[int, JointType] = {
    int(mujoco.mjtJoint.mjJNT_FREE): "free",
    int(mujoco.mjtJoint.mjJNT_BALL): "ball",
    int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
    int(mujoco.mjtJoint.mjJNT_HINGE): "hinge",
}
_NQ = {"free": 7, "ball": 4, "slide": 1, "hinge": 1}
_NV = {"free": 6, "ball": 3, "slide": 1, "hinge": 1}

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Joint:
    """One row of the joint table.

    Attributes:
        name: joint name in the MJCF file.
        type: ``"free"``, ``"ball"``, ``"slide"`` or ``"hinge"``.
        id: MuJoCo joint id.
        qpos_adr: first index of the joint in ``q``.
        dof_adr: first index of the joint in ``dq`` and the Jacobian columns.
        nq: number of position coordinates (7, 4, 1, 1).
        nv: number of velocity coordinates (6, 3, 1, 1).
        limited: whether ``lower``/``upper`` bound the joint (hinge and slide only).
        lower: lower limit [rad or m], ``-inf`` when unlimited.
        upper: upper limit [rad or m], ``+inf`` when unlimited.
        actuated: whether an actuator drives this joint.
    """

    name: str
    type: JointType
    id: int
    qpos_adr: int
    dof_adr: int
    nq: int
    nv: int
    limited: bool
    lower: float
    upper: float
    actuated: bool


@dataclass(frozen=True)
class Frame:
    """A named frame: a site or a body origin.

    Attributes:
        name: the name as given to :meth:`Robot.frame`.
        kind: ``"site"`` or ``"body"``.
        id: MuJoCo id of the site or body.
        body_id: id of the body the frame moves with.
    """

    name: str
    kind: FrameKind
    id: int
    body_id: int


def _actuated_joints(model: mujoco.MjModel) -> set[int]:
    """Ids of the joints an actuator drives directly."""
    kinds = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
    return {
        int(model.actuator_trnid[a, 0])
        for a in range(model.nu)
        if int(model.actuator_trntype[a]) in kinds
    }


def _joint_table(model: mujoco.MjModel) -> tuple[Joint, ...]:
    """One :class:`Joint` row per MuJoCo joint, in model order."""
    actuated = _actuated_joints(model)
    joints = []
    for j in range(model.njnt):
        jtype = _JOINT_TYPES[int(model.jnt_type[j])]
        limited = bool(model.jnt_limited[j]) and jtype in ("hinge", "slide")
        lo, hi = (float(v) for v in model.jnt_range[j]) if limited else (-np.inf, np.inf)
        joints.append(
            Joint(
                name=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}",
                type=jtype,
                id=j,
                qpos_adr=int(model.jnt_qposadr[j]),
                dof_adr=int(model.jnt_dofadr[j]),
                nq=_NQ[jtype],
                nv=_NV[jtype],
                limited=limited,
                lower=lo,
                upper=hi,
                actuated=j in actuated,
            )
        )
    return tuple(joints)


def _frame_table(model: mujoco.MjModel) -> dict[str, Frame]:
    """Named bodies and sites; a site wins over a body of the same name."""
    frames: dict[str, Frame] = {}
    for b in range(model.nbody):
        bname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        if bname:
            frames[bname] = Frame(bname, "body", b, b)
    for s in range(model.nsite):
        sname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, s)
        if sname:
            frames[sname] = Frame(sname, "site", s, int(model.site_bodyid[s]))
    return frames


@dataclass(frozen=True)
class FrameView:
    """Live views of one frame in a robot's ``MjData`` (see :meth:`Robot.frame_view`).

    The arrays are views, not copies: they show the frame after the latest forward
    kinematics of that robot (:meth:`Robot.set_q`).

    Attributes:
        frame: the frame.
        position: world position (3,) [m].
        rotation: world rotation matrix, flat row-major (9,).
        axes: the frame's x and y axes as rows (2, 3) (columns 0 and 1 of the rotation).
        model, data: the robot's model and data.
    """

    frame: Frame
    position: FloatArray
    rotation: FloatArray
    axes: FloatArray
    model: mujoco.MjModel
    data: mujoco.MjData

    def jacobian(self, jacp: FloatArray | None, jacr: FloatArray | None) -> None:
        """Write the world-aligned position (3, nv) and rotation (3, nv) Jacobians of the
        frame's origin into ``jacp`` / ``jacr`` (either may be ``None``); needs
        ``mj_comPos`` after the kinematics (:meth:`Robot.set_q` runs both)."""
        if self.frame.kind == "site":
            mujoco.mj_jacSite(self.model, self.data, jacp, jacr, self.frame.id)
        else:
            mujoco.mj_jacBody(self.model, self.data, jacp, jacr, self.frame.id)


class Robot:
    """A robot model: joint table, frames, forward kinematics and Jacobians.

    Build one with :meth:`load` (a bundled model by name), :meth:`from_mjcf`
    (a file) or :meth:`from_xml_string` (an inline MJCF string).

    Args:
        model: a compiled MuJoCo model.
        name: a short name for messages.
        source: where the model came from (path or ``"<string>"``).
    """

    def __init__(self, model: mujoco.MjModel, *, name: str = "robot", source: str = "") -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.name = name
        self.source = source
        self.nq = int(model.nq)
        self.nv = int(model.nv)
        self.joints: tuple[Joint, ...] = _joint_table(model)
        self._joint_by_name = {j.name: j for j in self.joints}
        self._set_limits()
        scalar = [jt for jt in self.joints if jt.type in ("hinge", "slide")]
        #: qpos indices of the hinge and slide joints (model order).
        self.scalar_qpos = np.array([jt.qpos_adr for jt in scalar], dtype=int)
        #: dof indices of the same joints: ``q[scalar_qpos]`` and ``dq[scalar_dofs]`` are
        #: the same coordinates.
        self.scalar_dofs = np.array([jt.dof_adr for jt in scalar], dtype=int)
        self._quat_slices = [
            slice(jt.qpos_adr + (3 if jt.type == "free" else 0), jt.qpos_adr + jt.nq)
            for jt in self.joints
            if jt.type in ("free", "ball")
        ]
        self.has_floating_base = any(jt.type == "free" for jt in self.joints)
        self._frames = _frame_table(model)
        # Scratch buffers and live views: reused by every call, owned by this robot.
        self._jac = np.zeros((6, self.nv))
        self._views: dict[str, FrameView] = {}
        #: Solvers prepared on this robot by callers that keep them between calls (e.g.
        #: :func:`robot_ik.ik.solve` for repeated calls with the same tasks). Owned by the
        #: robot like its ``MjData``: not thread-safe, one thread per robot.
        self.solver_cache: dict[Hashable, Any] = {}

    def _set_limits(self) -> None:
        """Limits in position coordinates (nq) and in velocity coordinates (nv).

        Only hinge and slide joints can be limited, and for them qpos and dof indices
        are in one-to-one correspondence.
        """
        self.lower = np.full(self.nq, -np.inf)
        self.upper = np.full(self.nq, np.inf)
        self.dof_lower = np.full(self.nv, -np.inf)
        self.dof_upper = np.full(self.nv, np.inf)
        limited = [jt for jt in self.joints if jt.limited]
        for jt in limited:
            self.lower[jt.qpos_adr] = self.dof_lower[jt.dof_adr] = jt.lower
            self.upper[jt.qpos_adr] = self.dof_upper[jt.dof_adr] = jt.upper
        self.limited_qpos = np.array([jt.qpos_adr for jt in limited], dtype=int)
        self.limited_dofs = np.array([jt.dof_adr for jt in limited], dtype=int)

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, name: str) -> Robot:
        """Load a bundled model by name (see ``robot-ik models``)."""
        import robot_ik.models as models

        return cls.from_mjcf(models.mjcf_path(name), name=name)

    @classmethod
    def from_mjcf(cls, path: str | os.PathLike[str], *, name: str | None = None) -> Robot:
        """Compile an MJCF file.

        Raises:
            ModelError: the file is missing or MuJoCo cannot compile it; the
                message holds the file name and MuJoCo's own message.
        """
        p = Path(path)
        if not p.is_file():
            raise ModelError(f"MJCF file not found: {p}")
        try:
            model = mujoco.MjModel.from_xml_path(str(p))
        except ValueError as exc:
            raise ModelError(f"cannot load MJCF file {p}: {exc}") from None
        return cls(model, name=name or p.stem, source=str(p))

    @classmethod
    def from_xml_string(cls, xml: str, *, name: str = "inline") -> Robot:
        """Compile an MJCF document given as a string."""
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:
            raise ModelError(f"cannot load MJCF string {name!r}: {exc}") from None
        return cls(model, name=name, source="<string>")

    def copy(self) -> Robot:
        """A new Robot on the same model with its own ``MjData``."""
        return Robot(self.model, name=self.name, source=self.source)

    # ------------------------------------------------------------------- tables
    @property
    def model_name(self) -> str:
        """The ``<mujoco model="...">`` name of the MJCF file (may differ from ``name``)."""
        return bytes(self.model.names[: self.model.names.index(b"\0")]).decode()

    @property
    def identities(self) -> tuple[str, ...]:
        """Names this robot answers to: ``name``, the MJCF model name, the file's stem."""
        out = [self.name, self.model_name]
        if self.source and self.source != "<string>":
            out.append(Path(self.source).stem)
        return tuple(dict.fromkeys(n for n in out if n))

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of all joints, in model order."""
        return tuple(j.name for j in self.joints)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Names of all frames (sites and named bodies), sorted."""
        return tuple(sorted(self._frames))

    def joint(self, name: str) -> Joint:
        """The joint table row for ``name``.

        Raises:
            UnknownNameError: listing the joint names.
        """
        try:
            return self._joint_by_name[name]
        except KeyError:
            raise UnknownNameError("joint", name, self.joint_names) from None

    def frame(self, frame: str | Frame) -> Frame:
        """Resolve a frame name (site or body).

        Raises:
            UnknownNameError: listing the frame names.
        """
        if isinstance(frame, Frame):
            return frame
        try:
            return self._frames[frame]
        except (KeyError, TypeError):
            raise UnknownNameError("frame", str(frame), self._frames) from None

    def point_on_body(
        self, frame: str | Frame, offset: ArrayLike | None = None
    ) -> tuple[int, FloatArray]:
        """The body a point of ``frame`` (its origin, or ``offset`` [m] in its axes) is
        fixed on, and the point in that body's frame (3,) [m]: a site's point is moved
        through the site's placement on its body (what compiled code gathers from
        ``data.xpos`` / ``data.xmat`` alone).

        Raises:
            UnknownNameError: listing the frame names.
        """
        f = self.frame(frame)
        c = np.zeros(3) if offset is None else np.array(offset, dtype=float).reshape(3)
        if f.kind == "site":
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, self.model.site_quat[f.id])
            c = self.model.site_pos[f.id] + rot.reshape(3, 3) @ c
        return f.body_id, c

    @property
    def dof_chains(self) -> NDArray[np.int64]:
        """``(nbody, depth)`` per body the dofs that move it, from its own last dof up
        the tree (MuJoCo's ``dof_parentid`` chain, the order of ``mj_jac``), padded with
        ``-1``; made once per robot (what compiled point Jacobians walk)."""
        chains: NDArray[np.int64] | None = self.__dict__.get("_dof_chains")
        if chains is None:
            m = self.model
            rows: list[list[int]] = []
            for b in range(m.nbody):
                while b and not m.body_dofnum[b]:
                    b = int(m.body_parentid[b])
                row: list[int] = []
                i = int(m.body_dofadr[b] + m.body_dofnum[b] - 1) if b else -1
                while i >= 0:
                    row.append(i)
                    i = int(m.dof_parentid[i])
                rows.append(row)
            depth = max(1, *(len(r) for r in rows))
            chains = np.full((m.nbody, depth), -1, dtype=np.int64)
            for b, row in enumerate(rows):
                chains[b, : len(row)] = row
            self.__dict__["_dof_chains"] = chains
        return chains

    def frame_dofs(self, frame: str | Frame) -> tuple[int, ...]:
        """Velocity coordinates (Jacobian columns) that can move ``frame``, ascending:
        the dofs of the frame's body and of all its ancestors."""
        m = self.model
        b = self.frame(frame).body_id
        dofs: list[int] = []
        while b > 0:
            a, n = int(m.body_dofadr[b]), int(m.body_dofnum[b])
            dofs.extend(range(a, a + n))
            b = int(m.body_parentid[b])
        return tuple(sorted(dofs))

    @property
    def quaternion_slices(self) -> tuple[slice, ...]:
        """Slices of ``q`` holding the unit quaternions of free and ball joints."""
        return tuple(self._quat_slices)

    @property
    def q_neutral(self) -> FloatArray:
        """The model's reference configuration ``qpos0``, clipped into the limits."""
        return self.clip_to_limits(np.array(self.model.qpos0, dtype=float))

    # ------------------------------------------------------------ validation
    def check_q(self, q: ArrayLike, *, name: str = "q") -> FloatArray:
        """Return ``q`` as a float array of shape ``(nq,)`` or raise.

        Raises:
            InputError: wrong shape, or NaN / inf anywhere (naming the joint).
        """
        return self._check_vector(q, self.nq, name, self._qpos_owner)

    def check_dq(self, dq: ArrayLike, *, name: str = "dq") -> FloatArray:
        """Return ``dq`` as a float array of shape ``(nv,)`` or raise."""
        return self._check_vector(dq, self.nv, name, self._dof_owner)

    def _qpos_owner(self, i: int) -> str:
        for jt in self.joints:
            if jt.qpos_adr <= i < jt.qpos_adr + jt.nq:
                return jt.name
        return "?"

    def _dof_owner(self, i: int) -> str:
        for jt in self.joints:
            if jt.dof_adr <= i < jt.dof_adr + jt.nv:
                return jt.name
        return "?"

    def _check_vector(
        self, x: ArrayLike, n: int, name: str, owner: Callable[[int], str]
    ) -> FloatArray:
        try:
            arr = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{name} must be an array of {n} numbers: {exc}") from None
        if arr.shape != (n,):
            raise InputError(
                f"{name} has shape {arr.shape}, expected ({n},) for robot {self.name!r}"
            )
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"{name} contains {arr[i]} at index {i} (joint {owner(i)!r}); "
                "every value must be finite"
            )
        return arr

    # -------------------------------------------------------------- kinematics
    def forward(self, q: ArrayLike) -> None:
        """Run forward kinematics at ``q`` (validated) into ``self.data``."""
        self.set_q(self.check_q(q))

    def set_q(self, q: FloatArray) -> None:
        """Forward kinematics at an already validated ``q`` (nq,) into ``self.data``, with
        no checks: for hot loops that validated ``q`` once (:meth:`check_q`). Runs
        ``mj_kinematics`` and ``mj_comPos`` (what the Jacobians need)."""
        d = self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)

    def frame_pose(self, q: ArrayLike, frame: str | Frame) -> tuple[FloatArray, FloatArray]:
        """Position [m] and unit quaternion (w, x, y, z) of ``frame`` in the world.

        Args:
            q: configuration, shape ``(nq,)``.
            frame: a site or body name.
        """
        f = self.frame(frame)
        self.forward(q)
        return self._pose(f)

    def frame_transform(self, q: ArrayLike, frame: str | Frame) -> FloatArray:
        """The 4×4 homogeneous transform ``T_world_frame``."""
        f = self.frame(frame)
        self.forward(q)
        pos, rot = self.current_position_rotation(f)
        T = np.eye(4)
        T[:3, :3] = rot
        T[:3, 3] = pos
        return T

    def current_position_rotation(self, frame: str | Frame) -> tuple[FloatArray, FloatArray]:
        """World position (3,) [m] and 3×3 rotation of ``frame`` after the latest forward
        kinematics (:meth:`forward` / :meth:`set_q`), as copies."""
        f = self.frame(frame)
        d = self.data
        if f.kind == "site":
            return d.site_xpos[f.id].copy(), d.site_xmat[f.id].reshape(3, 3).copy()
        return d.xpos[f.id].copy(), d.xmat[f.id].reshape(3, 3).copy()

    def _pose(self, f: Frame) -> tuple[FloatArray, FloatArray]:
        d = self.data
        if f.kind == "site":
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, d.site_xmat[f.id])
            return d.site_xpos[f.id].copy(), quat
        return d.xpos[f.id].copy(), d.xquat[f.id].copy()

    def jacobian(self, q: ArrayLike, frame: str | Frame) -> FloatArray:
        """World-aligned 6×nv Jacobian of ``frame``'s origin: rows linear then angular."""
        f = self.frame(frame)
        self.forward(q)
        return self._jacobian(f).copy()

    def _jacobian(self, f: Frame) -> FloatArray:
        """Jacobian from the current ``data`` into a scratch buffer (not a copy)."""
        jac = self._jac
        if f.kind == "site":
            mujoco.mj_jacSite(self.model, self.data, jac[:3], jac[3:], f.id)
        else:
            mujoco.mj_jacBody(self.model, self.data, jac[:3], jac[3:], f.id)
        return jac

    def frame_view(self, frame: str | Frame) -> FrameView:
        """Live views of ``frame``'s position and rotation in ``self.data`` and its
        Jacobian writer (:class:`FrameView`), made once per frame and kept by the robot.

        Raises:
            UnknownNameError: listing the frame names.
        """
        view = self._views.get(frame) if type(frame) is str else None
        if view is not None:
            return view
        f = self.frame(frame)
        d = self.data
        pos, rot = (d.site_xpos, d.site_xmat) if f.kind == "site" else (d.xpos, d.xmat)
        r = rot[f.id]
        view = FrameView(f, pos[f.id], r, r.reshape(3, 3).T[:2], self.model, d)
        if type(frame) is str:
            self._views[frame] = view
        return view

    # ---------------------------------------------------- configuration space
    def integrate(self, q: ArrayLike, dq: ArrayLike, dt: float = 1.0) -> FloatArray:
        """``q ⊕ dq·dt``: move along the tangent vector ``dq`` for ``dt``.

        Quaternion coordinates of free and ball joints are integrated on the
        unit sphere (MuJoCo's ``mj_integratePos``).
        """
        out = self.check_q(q).copy()
        mujoco.mj_integratePos(self.model, out, self.check_dq(dq), float(dt))
        return out

    def difference(self, q1: ArrayLike, q2: ArrayLike) -> FloatArray:
        """Tangent vector ``dq`` with ``integrate(q1, dq) == q2`` (``q2 ⊖ q1``)."""
        a = self.check_q(q1, name="q1")
        b = self.check_q(q2, name="q2")
        dq = np.empty(self.nv)
        mujoco.mj_differentiatePos(self.model, dq, 1.0, a, b)
        return dq

    def clip_to_limits(self, q: ArrayLike) -> FloatArray:
        """Clip limited joints into their range and normalize quaternions."""
        out = np.clip(self.check_q(q), self.lower, self.upper)
        for s in self._quat_slices:
            n = np.linalg.norm(out[s])
            out[s] = out[s] / n if n > 1e-12 else np.array([1.0, 0.0, 0.0, 0.0])
        return out

    def within_limits(self, q: ArrayLike, *, tol: float = 1e-9) -> bool:
        """Whether every limited joint of ``q`` lies in its range (± ``tol``)."""
        arr = self.check_q(q)
        return bool(np.all(arr >= self.lower - tol) and np.all(arr <= self.upper + tol))

    def random_q(
        self, rng: np.random.Generator, *, margin: float = 0.0, unlimited_range: float = np.pi
    ) -> FloatArray:
        """A random configuration: uniform in each limited range (shrunk by
        ``margin`` on both sides), uniform in ±``unlimited_range`` for unlimited
        hinges, a uniform random unit quaternion for ball joints, and the
        reference position with identity orientation for a free joint.
        """
        q = np.array(self.model.qpos0, dtype=float)
        for jt in self.joints:
            a = jt.qpos_adr
            if jt.type in ("hinge", "slide"):
                lo, hi = (
                    (jt.lower + margin, jt.upper - margin)
                    if jt.limited
                    else (-unlimited_range, unlimited_range)
                )
                q[a] = rng.uniform(lo, hi)
            elif jt.type == "ball":
                v = rng.normal(size=4)
                q[a : a + 4] = v / np.linalg.norm(v)
        return q

    def names_to_q(self, values: dict[str, float], q: ArrayLike | None = None) -> FloatArray:
        """A configuration from ``{joint name: value}``, other coordinates from
        ``q`` (default: :attr:`q_neutral`). Only hinge and slide joints can be named.
        """
        out = self.q_neutral if q is None else self.check_q(q).copy()
        for name, v in values.items():
            jt = self.joint(name)
            if jt.nq != 1:
                raise InputError(f"joint {name!r} is a {jt.type} joint; name only hinge or slide")
            fv = float(v)
            if not np.isfinite(fv):
                raise InputError(f"value for joint {name!r} is {fv}; it must be finite")
            out[jt.qpos_adr] = fv
        return out

    def q_to_names(self, q: ArrayLike) -> dict[str, float]:
        """``{joint name: value}`` for the hinge and slide joints of ``q``."""
        arr = self.check_q(q)
        return {jt.name: float(arr[jt.qpos_adr]) for jt in self.joints if jt.nq == 1}

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, joints={len(self.joints)}, "
            f"frames={len(self._frames)})"
        )


def joint_vector(robot: Robot, names: Sequence[str]) -> NDArray[np.int_]:
    """qpos indices of the named scalar (hinge/slide) joints, in the given order."""
    idx = []
    for n in names:
        jt = robot.joint(n)
        if jt.nq != 1:
            raise InputError(f"joint {n!r} is a {jt.type} joint; expected hinge or slide")
        idx.append(jt.qpos_adr)
    return np.array(idx, dtype=int)


def load_robot(spec: str | os.PathLike[str]) -> Robot:
    """A bundled model by name (``"op3"``), or an MJCF file by path (``.xml`` or with a ``/``).

    Raises:
        UnknownNameError: no bundled model of that name.
        ModelError: the MJCF file is missing or invalid.
    """
    text = os.fspath(spec)
    if text.endswith(".xml") or os.sep in text or "/" in text:
        return Robot.from_mjcf(text)
    return Robot.load(text)
