"""Retargeting maps: which human joint (or marker) drives which robot frame, and how.

A mapping is a TOML file; the bundled ones live beside each model
(``models/op3/map_cmu.toml``, ``models/so101/map_right_arm.toml``,
``models/koch/map_right_arm.toml``) and load by robot name with :func:`bundled_mapping`.
The format::

    robot = "op3"                   # the model the frames belong to
    source = "bvh"                  # "bvh" (joints with rotations) or "markers" (positions)
    up_axis = "y"                   # the capture's up axis: BVH is Y-up, C3D usually Z-up
    description = "..."

    [[keypoint]]
    frame = "pelvis"                # robot site or body
    human = ["Hips"]                # candidate human names, the first one present is used
    root = true                     # exactly one root: it carries the scaled translation
    segment = ["Hips"]              # human joint whose rotation gives orientation targets
    position_weight = 10.0          # task weights (0 = no task for that part)
    orientation_weight = 2.0

    [[keypoint]]
    frame = "l_knee"                # a keypoint is named by its frame, or by ``name``
    human = ["LeftLeg", "LeftKnee"]
    parent = "l_hip"                # the keypoint this bone starts from
    mode = "direction"              # how the robot bone is placed, see below
    position_weight = 1.0

    [chains]                        # per-limb chains: their scale is reported and
    left_leg = ["pelvis", "l_hip", "l_knee", "l_ankle"]   # the root moves with the mean
    [root]                          # scale of these chains
    scale_chains = ["left_leg", "right_leg"]

    [[foot]]                        # feet, for contacts (floating-base robots)
    side = "left"                   # "left" or "right" (sets the trajectory flag)
    frame = "l_foot"                # a keypoint frame: the sole (z axis up)
    points = ["l_foot", "l_toe"]    # keypoint frames that must stay above the floor

A keypoint can be a point on a body, so that a model needs no edited MJCF for soles or
hip centres: ``offset = [x, y, z]`` [m] in the frame's own axes. One frame can then serve
two keypoints (the ankle body as the ankle and, offset, as the sole): give the second a
``name``, which parents, chains and feet refer to::

    [[keypoint]]
    name = "left_sole"
    frame = "left_ankle_roll_link"
    offset = [0.035, 0.0, -0.035]

Bone modes (the robot bone goes from the parent's target to this keypoint's target):

* ``direction``: along the human bone's current direction, with the robot's length.
* ``rigid``: the robot's reference bone vector turned by the human ``segment``'s rotation
  since the reference pose (needs rotations: BVH sources). For bones whose shape differs
  between human and robot: the foot, the hip and shoulder offsets.
* ``offset``: the robot's reference vector from the chain root plus the human
  displacement since the reference pose, scaled by the chain's scale (arms on a fixed
  base: the reference pose maps onto the robot's reference pose).

Optional tables: ``[scale]`` (``chain = factor``: a factor on the measured scale of the
chain's ``offset`` bones, below 1 to keep a human's reach inside a smaller workspace),
``[contact]`` (``height`` [m], ``speed`` [m/s], ``release_height``, ``release_speed``,
``release_tilt`` [deg], ``weight``), ``[posture]`` (``weight``, ``default_gain``, ``gains =
{joint = gain}``), ``[limits]`` (``velocity`` [rad/s]), ``[filter]`` (``cutoff`` [Hz] for
the offline Butterworth, ``min_cutoff`` [Hz] and ``beta`` for the live One Euro filter),
``[ik]`` (``method``, ``max_iter``), ``[collision]`` (``enabled``, ``margin`` [m],
``weight``, ``pairs = [[["left_elbow_link"], ["torso_link"]], ...]``: bodies against
bodies; default pairs from the model), ``[direction]`` (``weight``: of the limb-direction
task, :class:`~robot_ik.retarget.direction_task.DirectionTask`, on a floating base;
default 0, none; ``scales = {kind = factor}``: a factor on the rows of each kind of
segment, ``upper_arm``, ``forearm``, ``thigh``, ``shank``, ``trunk``), ``[reference]``
(``q = {joint = value}``: the robot pose that corresponds to the human reference pose,
default the model's neutral pose; ``human = "auto" | "first" | "rest"``: the default
human reference, see
:func:`robot_ik.retarget.calibrate.calibrate`; a rest pose that is not a T-pose is turned
into one when ``q`` is a T-pose).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping as MappingABC
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, NamedTuple, cast

from robot_ik.config import Fields, read_document
from robot_ik.errors import ConfigError

BoneMode = Literal["direction", "rigid", "offset"]
BONE_MODES: tuple[str, ...] = ("direction", "rigid", "offset")
SOURCES: tuple[str, ...] = ("bvh", "markers")
UP_AXES: tuple[str, ...] = ("x", "y", "z")
SIDES: tuple[str, ...] = ("left", "right")
REFERENCE_HUMANS: tuple[str, ...] = ("auto", "first", "rest")

__all__ = [
    "BONE_MODES",
    "CollisionParams",
    "ContactParams",
    "FilterParams",
    "Foot",
    "Keypoint",
    "RetargetMap",
    "bundled_mapping",
    "bundled_mapping_path",
    "load_mapping",
    "parse_mapping",
]

_TOP_KEYS = (
    "robot",
    "source",
    "up_axis",
    "description",
    "keypoint",
    "chains",
    "root",
    "foot",
    "contact",
    "posture",
    "limits",
    "filter",
    "ik",
    "reference",
    "scale",
    "collision",
    "direction",
)
_KEYPOINT_KEYS = (
    "frame",
    "human",
    "parent",
    "mode",
    "root",
    "segment",
    "position_weight",
    "orientation_weight",
    "name",
    "offset",
)


@dataclass(frozen=True)
class Keypoint:
    """One robot point driven by one human joint or marker.

    Attributes:
        frame: robot site or body name.
        name: the keypoint's name (parents, chains and feet refer to it); default
            ``frame``.
        offset: ``(x, y, z)`` [m] of the point in the frame's axes, or ``None`` for the
            frame's origin.
        human: candidate human names; the first one the capture has is used.
        parent: the keypoint this bone starts from, by name (``None`` for the root).
        mode: ``"direction"``, ``"rigid"`` or ``"offset"`` (see the module docstring).
        segment: candidate human joints whose rotation drives ``rigid`` bones and
            orientation targets (default: ``human``).
        position_weight: weight of the position task (0: no position task).
        orientation_weight: weight of the orientation task (0: none).
    """

    frame: str
    human: tuple[str, ...]
    parent: str | None = None
    mode: BoneMode = "direction"
    segment: tuple[str, ...] = ()
    position_weight: float = 1.0
    orientation_weight: float = 0.0
    name: str = ""
    offset: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not self.name:
            object.__setattr__(self, "name", self.frame)

    @property
    def segment_names(self) -> tuple[str, ...]:
        """The segment candidates, defaulting to the human candidates."""
        return self.segment or self.human

    @property
    def needs_rotation(self) -> bool:
        """Whether the keypoint needs human rotations (rigid bone or orientation task)."""
        return self.mode == "rigid" or self.orientation_weight > 0.0


@dataclass(frozen=True)
class Foot:
    """A foot for contact handling.

    Attributes:
        side: ``"left"`` or ``"right"``.
        frame: the sole keypoint's name (its frame's z axis up at rest).
        points: names of the keypoints kept above the floor.
    """

    side: str
    frame: str
    points: tuple[str, ...]


@dataclass(frozen=True)
class ContactParams:
    """Contact detection with hysteresis, on the human's foot scaled to the robot.

    A foot comes into contact when the human's foot (its lowest mapped joint, heights
    and speeds times the root scale) is below ``height`` [m] above the floor and moves
    slower than ``speed`` [m/s] horizontally; it leaves contact when it rises above
    ``release_height``, moves faster than ``release_speed`` or the sole target tilts
    more than ``release_tilt`` [deg] from level (the heel coming off at the end of a
    stance: a flat held foot could not follow it). ``None``: a fraction of the robot's
    foot length (:func:`robot_ik.retarget.retargeter.contact_thresholds`).
    """

    height: float | None = None
    speed: float | None = None
    release_height: float | None = None
    release_speed: float | None = None
    release_tilt: float = 90.0
    weight: float = 20.0


@dataclass(frozen=True)
class CollisionParams:
    """Self-collision avoidance in the IK (:mod:`robot_ik.ik.collision`).

    Attributes:
        enabled: whether the retargeter avoids self-collisions.
        margin: pairs of collision geoms closer than this are pushed apart [m].
        weight: weight of the distance task (well above the keypoints' for a hard stop).
        pairs: ``((bodies_a, bodies_b), ...)``: avoid every collision geom of the first
            bodies against every one of the second; empty: the model's defaults (bodies
            on different limbs, not parent and child, apart in the neutral pose).
    """

    enabled: bool = True
    margin: float = 0.02
    weight: float = 10.0
    pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = ()


@dataclass(frozen=True)
class FilterParams:
    """Filter settings: zero-phase Butterworth ``cutoff`` [Hz] offline (``order`` per
    pass), One Euro ``min_cutoff`` [Hz] and ``beta`` [s/m] live."""

    cutoff: float = 8.0
    order: int = 2
    min_cutoff: float = 2.0
    beta: float = 0.5


@dataclass(frozen=True)
class RetargetMap:
    """A parsed, validated mapping (see the module docstring for the file format).

    Attributes:
        robot: model name.
        source: ``"bvh"`` or ``"markers"``.
        up_axis: the capture's up axis, ``"x"``, ``"y"`` or ``"z"``.
        keypoints: in an order where every parent comes before its children.
        chains: ``{name: keypoint names from root to tip}``.
        root_scale_chains: chains whose mean scale moves the root.
        motion_scale: ``{chain: factor}`` on the measured scale of ``offset`` bones
            (``[scale]`` table; default 1).
        feet: contact feet (empty for fixed-base arms).
        contact: contact detection settings.
        posture_weight: weight of the posture task.
        posture_default_gain: gain of joints not in ``posture_gains``.
        posture_gains: ``{joint: gain}``.
        velocity_limit: joint speed bound [rad/s] (or [m/s] for slides).
        filter: filter settings.
        collision: self-collision avoidance settings.
        direction_weight: weight of the limb-direction task (``[direction] weight``;
            0: none).
        direction_scales: ``{segment kind: factor}`` on that task's rows (default 1).
        method: IK method name.
        max_iter: IK iterations per frame.
        reference_q: ``{joint: value}`` robot reference pose (over the neutral pose).
        reference_human: default human reference (``"auto"``, ``"first"``, ``"rest"``).
        description: free text.
        path: the file it came from, for messages.
    """

    robot: str
    source: str
    up_axis: str
    keypoints: tuple[Keypoint, ...]
    chains: dict[str, tuple[str, ...]] = field(default_factory=dict)
    root_scale_chains: tuple[str, ...] = ()
    motion_scale: dict[str, float] = field(default_factory=dict)
    feet: tuple[Foot, ...] = ()
    contact: ContactParams = ContactParams()
    posture_weight: float = 0.05
    posture_default_gain: float = 1.0
    posture_gains: dict[str, float] = field(default_factory=dict)
    velocity_limit: float = 8.0
    filter: FilterParams = FilterParams()
    collision: CollisionParams = CollisionParams()
    direction_weight: float = 0.0
    direction_scales: dict[str, float] = field(default_factory=dict)
    method: str = "dls"
    max_iter: int = 4
    reference_q: dict[str, float] = field(default_factory=dict)
    reference_human: str | None = None
    description: str = ""
    path: str = "<string>"

    @property
    def root(self) -> Keypoint:
        """The root keypoint."""
        return next(k for k in self.keypoints if k.parent is None)

    @property
    def frames(self) -> tuple[str, ...]:
        """Robot frames of the keypoints, in keypoint order (a frame may repeat)."""
        return tuple(k.frame for k in self.keypoints)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the keypoints, in keypoint order (unique)."""
        return tuple(k.name for k in self.keypoints)

    def keypoint(self, name: str) -> Keypoint:
        """The keypoint of that name.

        Raises:
            ConfigError: naming it and listing the keypoint names.
        """
        for k in self.keypoints:
            if k.name == name:
                return k
        raise Fields(self.path, "").error(_unknown("keypoint", name, self.names))

    def chain_of(self, keypoint: str) -> str | None:
        """The first chain that contains the keypoint (``None`` if none does)."""
        for name, members in self.chains.items():
            if keypoint in members:
                return name
        return None

    def resolve(self, names: Sequence[str]) -> dict[str, str]:
        """Match every keypoint's human candidates against the capture's names.

        Args:
            names: the joint (or marker) names of the capture.

        Returns:
            ``{keypoint name: human name}``.

        Raises:
            ConfigError: a keypoint none of whose candidates the capture has; the
                message names the keypoint, the candidates and the capture's names.
        """
        return {k.name: self._pick(k.name, k.human, names, "human") for k in self.keypoints}

    def resolve_segments(self, names: Sequence[str]) -> dict[str, str]:
        """``{keypoint name: human segment joint}`` for keypoints that need rotations."""
        return {
            k.name: self._pick(k.name, k.segment_names, names, "segment")
            for k in self.keypoints
            if k.needs_rotation
        }

    def _pick(self, keypoint: str, cands: tuple[str, ...], names: Sequence[str], key: str) -> str:
        """The first of ``cands`` among the capture's ``names`` (``key``: which list, for
        the message)."""
        have = set(names)
        for c in cands:
            if c in have:
                return c
        shown = ", ".join(names) if names else "(none)"
        raise Fields(self.path, f"keypoint {keypoint!r}").error(
            f"none of the {key} names {list(cands)} is in the capture; its names: {shown}"
        )


# ------------------------------------------------------------------- parsing
def parse_mapping(data: MappingABC[str, Any], *, path: str = "<string>") -> RetargetMap:
    """Validate a mapping given as parsed TOML (see the module docstring).

    Each table is checked by its own function below; every message names the file,
    the key and what would be valid (:class:`robot_ik.config.Fields`).

    Raises:
        ConfigError: naming the file, the key and what would be valid.
    """
    top = Fields(path, "")
    Fields(path, "top level").unknown_keys(data, _TOP_KEYS)
    source = top.at("source").choice(data.get("source", "bvh"), SOURCES)
    keypoints = _parse_keypoints(path, data.get("keypoint"), source=source)
    names = tuple(k.name for k in keypoints)
    chains = _parse_chains(top.at("chains"), data.get("chains", {}), names)
    posture = _parse_posture(top.at("posture"), data.get("posture", {}))
    method, max_iter = _parse_ik(top.at("ik"), data.get("ik", {}))
    reference = _parse_reference(top.at("reference"), data.get("reference", {}))
    direction = _parse_direction(top.at("direction"), data.get("direction", {}))
    return RetargetMap(
        robot=top.at("robot").text(data.get("robot")),
        source=source,
        up_axis=top.at("up_axis").choice(str(data.get("up_axis", "y")).lower(), UP_AXES),
        keypoints=keypoints,
        chains=chains,
        root_scale_chains=_parse_root(top.at("root"), data.get("root", {}), chains),
        motion_scale=_parse_motion_scale(top.at("scale"), data.get("scale", {}), chains),
        feet=_parse_feet(path, data.get("foot", []), names),
        contact=_parse_contact(top.at("contact"), data.get("contact", {})),
        posture_weight=posture.weight,
        posture_default_gain=posture.default_gain,
        posture_gains=posture.gains,
        velocity_limit=_parse_limits(top.at("limits"), data.get("limits", {})),
        filter=_parse_filter(top.at("filter"), data.get("filter", {})),
        collision=_parse_collision(top.at("collision"), data.get("collision", {})),
        direction_weight=direction.weight,
        direction_scales=direction.scales,
        method=method,
        max_iter=max_iter,
        reference_q=reference.q,
        reference_human=reference.human,
        description=str(data.get("description", "")),
        path=path,
    )


def _unknown(kind: str, name: str, valid: Sequence[str]) -> str:
    """The message for a reference to a keypoint or chain the file does not define."""
    return f"unknown {kind} {name!r}; {kind}s: {', '.join(valid) or '(none)'}"


def _parse_keypoints(path: str, raw: Any, *, source: str) -> tuple[Keypoint, ...]:
    """The ``[[keypoint]]`` tables, parents first.

    Refuses a name used twice, anything but exactly one root, an unknown parent or a
    parent cycle, and rotations asked of a marker capture (``source = "markers"``).
    """
    if not isinstance(raw, list) or not raw:
        raise Fields(path, "keypoint").error("expected one or more [[keypoint]] tables")
    keypoints: list[Keypoint] = []
    for i, table in enumerate(raw):
        kp = _parse_keypoint(path, i, table)
        if any(k.name == kp.name for k in keypoints):
            raise Fields(path, f"keypoint {kp.name!r}").error(
                'keypoint name used twice; give one of them a name = "..." '
                "(a frame may serve two keypoints)"
            )
        keypoints.append(kp)
    roots = [k.name for k in keypoints if k.parent is None]
    if len(roots) != 1:
        raise Fields(path, "keypoint").error(
            f"exactly one keypoint must have root = true; found {roots or 'none'}"
        )
    ordered = _parents_first(path, keypoints)
    if source == "markers":
        for k in ordered:
            if k.needs_rotation:
                raise Fields(path, f"keypoint {k.name!r}").error(
                    "markers carry no rotations: use mode 'direction' or 'offset' and "
                    "orientation_weight = 0"
                )
    return ordered


def _parse_keypoint(path: str, index: int, raw: Any) -> Keypoint:
    """One ``[[keypoint]]`` table; ``index`` (from 0) names it until its name is known."""
    first = Fields(path, f"keypoint #{index + 1}")
    t = first.table(raw)
    frame = first.at("frame").text(t.get("frame"))
    name = first.at("name").text(t.get("name", frame))
    at = Fields(path, f"keypoint {name!r}")
    at.unknown_keys(t, _KEYPOINT_KEYS)
    is_root = at.at("root").boolean(t.get("root", False))
    parent = t.get("parent")
    if is_root and parent is not None:
        raise at.error("the root keypoint has no parent")
    if not is_root:
        parent = at.at("parent").text(parent)
    offset = None
    if "offset" in t:
        x, y, z = at.at("offset").vector(t["offset"], size=3, unit="metres")
        offset = (x, y, z)
    return Keypoint(
        frame=frame,
        name=name,
        offset=offset,
        human=at.at("human").names(t.get("human")),
        parent=parent,
        mode=cast(BoneMode, at.at("mode").choice(t.get("mode", "direction"), BONE_MODES)),
        segment=at.at("segment").names(t["segment"]) if "segment" in t else (),
        position_weight=at.at("position_weight").num(t.get("position_weight", 1.0)),
        orientation_weight=at.at("orientation_weight").num(t.get("orientation_weight", 0.0)),
    )


def _parents_first(path: str, keypoints: list[Keypoint]) -> tuple[Keypoint, ...]:
    """Order keypoints parents first; refuse unknown parents and cycles."""
    by = {k.name: k for k in keypoints}
    for k in keypoints:
        if k.parent is not None and k.parent not in by:
            raise Fields(path, f"keypoint {k.name!r}.parent").error(
                _unknown("keypoint", k.parent, list(by))
            )
    out: list[Keypoint] = []
    done: set[str] = set()
    for k in keypoints:
        stack: list[Keypoint] = []
        cur: Keypoint | None = k
        while cur is not None and cur.name not in done:
            if cur in stack:
                cycle = " -> ".join(s.name for s in stack)
                raise Fields(path, "keypoint").error(f"parent cycle: {cycle}")
            stack.append(cur)
            cur = by[cur.parent] if cur.parent is not None else None
        for s in reversed(stack):
            out.append(s)
            done.add(s.name)
    return tuple(out)


def _parse_chains(at: Fields, raw: Any, keypoints: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """``[chains]``: ``name = [keypoints]``, each of two or more known keypoints."""
    chains: dict[str, tuple[str, ...]] = {}
    for name, members in at.table(raw).items():
        here = at.at(name)
        chain = here.names(members)
        for k in chain:
            if k not in keypoints:
                raise here.error(_unknown("keypoint", k, keypoints))
        if len(chain) < 2:
            raise here.error("a chain needs at least two keypoints")
        chains[name] = chain
    return chains


def _parse_root(at: Fields, raw: Any, chains: MappingABC[str, object]) -> tuple[str, ...]:
    """``[root] scale_chains``: the chains whose mean scale moves the root."""
    t = at.table(raw)
    at.unknown_keys(t, ("scale_chains",))
    if not t:
        return ()
    here = at.at("scale_chains")
    scale_chains = here.names(t["scale_chains"])
    for c in scale_chains:
        if c not in chains:
            raise here.error(_unknown("chain", c, list(chains)))
    return scale_chains


def _parse_motion_scale(at: Fields, raw: Any, chains: MappingABC[str, object]) -> dict[str, float]:
    """``[scale]``: ``chain = factor`` (> 0) on the measured scale of a chain."""
    scale: dict[str, float] = {}
    for name, factor in at.table(raw).items():
        here = at.at(name)
        if name not in chains:
            raise here.error(_unknown("chain", name, list(chains)))
        scale[name] = here.num(factor, strict=True)
    return scale


def _parse_feet(path: str, raw: Any, keypoints: Sequence[str]) -> tuple[Foot, ...]:
    """The ``[[foot]]`` tables: at most one per side, on known keypoints."""
    if not isinstance(raw, list):
        raise Fields(path, "foot").error(f"expected [[foot]] tables, got {raw!r}")
    feet: list[Foot] = []
    for i, table in enumerate(raw):
        at = Fields(path, f"foot #{i + 1}")
        t = at.table(table)
        at.unknown_keys(t, ("side", "frame", "points"))
        side = at.at("side").choice(t.get("side"), SIDES)
        frame = at.at("frame").text(t.get("frame"))
        points = at.at("points").names(t.get("points", [frame]))
        for k in (frame, *points):
            if k not in keypoints:
                raise at.error(_unknown("keypoint", k, keypoints))
        feet.append(Foot(side, frame, points))
    if len({f.side for f in feet}) != len(feet):
        raise Fields(path, "foot").error("each side may have one foot")
    return tuple(feet)


def _parse_contact(at: Fields, raw: Any) -> ContactParams:
    """``[contact]``: thresholds (given in pairs with their release, for hysteresis)."""
    t = at.table(raw)
    keys = tuple(f.name for f in fields(ContactParams))
    at.unknown_keys(t, keys)
    default = ContactParams()
    contact = ContactParams(
        **{k: at.at(k).num(t[k]) if k in t else getattr(default, k) for k in keys}
    )
    for on, off in (("height", "release_height"), ("speed", "release_speed")):
        a, b = getattr(contact, on), getattr(contact, off)
        if (a is None) != (b is None) or (a is not None and b < a):
            raise at.error(f"give {on} and {off} together, {off} >= {on} (hysteresis)")
    return contact


class _Posture(NamedTuple):
    """The ``[posture]`` table: task weight, default gain and per-joint gains."""

    weight: float
    default_gain: float
    gains: dict[str, float]


def _parse_posture(at: Fields, raw: Any) -> _Posture:
    """``[posture]``: ``weight``, ``default_gain``, ``gains = {joint = gain}``."""
    t = at.table(raw)
    at.unknown_keys(t, ("weight", "default_gain", "gains"))
    gains_at = at.at("gains")
    gains = {
        str(j): gains_at.at(str(j)).num(g) for j, g in gains_at.table(t.get("gains", {})).items()
    }
    return _Posture(
        weight=at.at("weight").num(t.get("weight", RetargetMap.posture_weight)),
        default_gain=at.at("default_gain").num(
            t.get("default_gain", RetargetMap.posture_default_gain)
        ),
        gains=gains,
    )


def _parse_limits(at: Fields, raw: Any) -> float:
    """``[limits] velocity`` [rad/s] (> 0)."""
    t = at.table(raw)
    at.unknown_keys(t, ("velocity",))
    return at.at("velocity").num(t.get("velocity", RetargetMap.velocity_limit), strict=True)


def _parse_filter(at: Fields, raw: Any) -> FilterParams:
    """``[filter]``: Butterworth ``cutoff`` [Hz] and ``order``, One Euro ``min_cutoff``
    [Hz] and ``beta``."""
    t = at.table(raw)
    at.unknown_keys(t, ("cutoff", "order", "min_cutoff", "beta"))
    d = FilterParams()
    return FilterParams(
        order=at.at("order").integer(t.get("order", d.order), low=1),
        cutoff=at.at("cutoff").num(t.get("cutoff", d.cutoff), strict=True),
        min_cutoff=at.at("min_cutoff").num(t.get("min_cutoff", d.min_cutoff), strict=True),
        beta=at.at("beta").num(t.get("beta", d.beta)),
    )


def _parse_ik(at: Fields, raw: Any) -> tuple[str, int]:
    """``[ik]``: ``(method, max_iter)``."""
    # Imported here so that reading a mapping does not load the IK solvers.
    from robot_ik.ik import METHODS

    t = at.table(raw)
    at.unknown_keys(t, ("method", "max_iter"))
    method = at.at("method").choice(t.get("method", RetargetMap.method), METHODS)
    max_iter = at.at("max_iter").integer(t.get("max_iter", RetargetMap.max_iter), low=1)
    return method, max_iter


class _Reference(NamedTuple):
    """The ``[reference]`` table: the robot's reference pose and the default human one."""

    q: dict[str, float]
    human: str | None


def _parse_reference(at: Fields, raw: Any) -> _Reference:
    """``[reference]``: ``q = {joint = value}`` and ``human = "auto" | "first" | "rest"``."""
    t = at.table(raw)
    at.unknown_keys(t, ("q", "human"))
    human = t.get("human")
    if human is not None:
        human = at.at("human").choice(human, REFERENCE_HUMANS)
    q_at = at.at("q")
    q = {
        str(j): q_at.at(str(j)).num(v, low=-math.inf) for j, v in q_at.table(t.get("q", {})).items()
    }
    return _Reference(q=q, human=human)


def _parse_collision(at: Fields, raw: Any) -> CollisionParams:
    """``[collision]``: ``enabled``, ``margin`` [m], ``weight``, ``pairs``."""
    t = at.table(raw)
    at.unknown_keys(t, ("enabled", "margin", "weight", "pairs"))
    d = CollisionParams()
    return CollisionParams(
        enabled=at.at("enabled").boolean(t.get("enabled", d.enabled)),
        margin=at.at("margin").num(t.get("margin", d.margin), strict=True),
        weight=at.at("weight").num(t.get("weight", d.weight)),
        pairs=_parse_pairs(at.at("pairs"), t.get("pairs", [])),
    )


# The kinds of limb segment (robot_ik.retarget.quality.limb_segments) a scale may name.
SEGMENT_KINDS: tuple[str, ...] = ("upper_arm", "forearm", "thigh", "shank", "trunk")


class _Direction(NamedTuple):
    """The ``[direction]`` table: the limb-direction task's weight and scales."""

    weight: float
    scales: dict[str, float]


def _parse_direction(at: Fields, raw: Any) -> _Direction:
    """``[direction]``: ``weight`` (>= 0) of the limb-direction task and ``scales =
    {kind = factor}`` (>= 0) per kind of segment."""
    t = at.table(raw)
    at.unknown_keys(t, ("weight", "scales"))
    s_at = at.at("scales")
    scales = {}
    for kind, v in s_at.table(t.get("scales", {})).items():
        scales[s_at.choice(kind, SEGMENT_KINDS)] = s_at.at(str(kind)).num(v)
    return _Direction(weight=at.at("weight").num(t.get("weight", 0.0)), scales=scales)


def _parse_pairs(at: Fields, raw: Any) -> tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]:
    """``pairs = [[bodies_a, bodies_b], ...]`` of ``[collision]``."""
    if not isinstance(raw, list):
        raise at.error(f"expected a list of [bodies, bodies], got {raw!r}")
    pairs = []
    for i, pair in enumerate(raw):
        here = Fields(at.source, f"{at.where}[{i}]")
        if not isinstance(pair, list) or len(pair) != 2:
            raise here.error(f"expected [bodies_a, bodies_b], got {pair!r}")
        pairs.append((here.names(pair[0]), here.names(pair[1])))
    return tuple(pairs)


def load_mapping(path: str | os.PathLike[str]) -> RetargetMap:
    """Read and validate a mapping file (through :func:`robot_ik.config.read_document`).

    Raises:
        ConfigError: missing file, TOML syntax error, or invalid content (the message
            names the file and the key).
    """
    return parse_mapping(read_document(path, kind="mapping file"), path=str(Path(path)))


def bundled_mapping_path(robot: str, *, source: str | None = None) -> Path:
    """The bundled mapping file of a model (``models/NAME/map_*.toml``).

    Args:
        robot: model name.
        source: the mapping's name after ``map_`` (``"cmu"``, ``"lafan1"``); default: the
            model's only mapping, or ``map_cmu.toml`` where it has several.

    Raises:
        UnknownNameError: no such model.
        ConfigError: the model has no bundled mapping, or several and none is
            ``map_cmu.toml``, or no ``map_SOURCE.toml``.
    """
    import robot_ik.models as models

    d = models.model_dir(robot)
    files = sorted(d.glob("map_*.toml"))
    names = ", ".join(f.name for f in files)
    if source is not None:
        for f in files:
            if f.name == f"map_{source}.toml":
                return f
        raise ConfigError(f"model {robot!r} has no mapping map_{source}.toml; mappings: {names}")
    if not files:
        raise ConfigError(
            f"model {robot!r} has no bundled retarget mapping (models/{robot}/map_*.toml); "
            "give one with --map FILE"
        )
    if len(files) > 1:
        for f in files:
            if f.name == "map_cmu.toml":
                return f
        raise ConfigError(
            f"model {robot!r} has several mappings ({names}); choose one with --map FILE"
        )
    return files[0]


def bundled_mapping(robot: str, *, source: str | None = None) -> RetargetMap:
    """Load the bundled mapping of a model by name (see :func:`bundled_mapping_path`)."""
    return load_mapping(bundled_mapping_path(robot, source=source))
