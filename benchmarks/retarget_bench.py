"""Retargeting onto humanoids beside GMR itself, scored by one neutral yardstick.

On ``g1``, ``toddlerbot`` and ``op3`` (the bundled models), on the shared CMU walks
(``cmu_131_01_walk_3dsmax.bvh``, ``cmu_02_01_walk.bvh``) and hop
(``cmu_131_03_hop_3dsmax.bvh``), in one run on one core (the process is pinned to one CPU
and BLAS to one thread; the tools run one after the other):

* this package: :class:`robot_ik.retarget.Retargeter` with the bundled mapping; frames/s
  of its retargeting loop (targets, filters, contacts, IK; loading and calibration
  excluded), the fastest of ``--repeat`` runs;
* GMR (General Motion Retargeting) itself, installed from a copy of
  ``../shared/peers/gmr`` into this environment, onto the makers' models it ships with
  (``unitree_g1``, ``stanford_toddy``; it has no OP3), the CMU clip converted as
  :mod:`gmr_peer` describes (LAFAN1 names, centimetres, one Euler order, per-bone rotation
  offsets from the reference pose); frames/s of its ``retarget`` loop alone (its reader and
  set-up excluded). Its reader's joint positions are checked against this package's.

Both outputs are scored by :func:`robot_ik.retarget.quality.assess` on the bundled model
(GMR's joint rows play by joint name: the bundled models keep the makers' joint names) with
the bundled mapping's segments and soles: limb-direction error, planted-foot speed,
penetration and floating, self-penetration, smoothness. The targets of the JSON's
``targets`` table are checked per case (``targets_met``). Each case also records the
retargeter with its limb-direction task off (``robot_ik_without_directions``, one run:
the bundled mappings' ``[direction] weight`` is the default) and the limb-direction
error the robot's joints can reach with that task alone, without and with the
self-collision rows (``direction_floor``, ``direction_floor_with_collisions``).

Beside them, the right-arm mapping onto ``so101`` and ``koch`` runs beside mink doing the
same per-frame IK (GMR retargets no arms): one ``FrameTask`` per mapped frame with the same
weights and targets, ``PostureTask``, ``ConfigurationLimit`` and ``VelocityLimit``,
``solve_ik`` with DAQP, repeated while the error drops by more than 1 mm, at most 10 times
per frame (GMR's loop).

Run: ``.venv/bin/python benchmarks/retarget_bench.py [--repeat 3] [--no-gmr] [--no-mink]``
(GMR: ``cp -r ../shared/peers/gmr /tmp/gmr && .venv/bin/pip install /tmp/gmr``); writes
``benchmarks/results/retarget_bench.json``. The machine is shared: figures drift with its
load (recorded in the JSON); ratios between the tools in one run are the stable figures.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from robot_ik.mocap import read_bvh  # noqa: E402
from robot_ik.retarget import HumanMotion, Retargeter, bundled_mapping, calibrate  # noqa: E402
from robot_ik.retarget.direction_task import DirectionTask  # noqa: E402
from robot_ik.retarget.quality import (  # noqa: E402
    QualityThresholds,
    assess,
    limb_segments,
)
from robot_ik.retarget.retargeter import RetargetResult, foot_skate  # noqa: E402
from robot_ik.retarget.targets import build_targets  # noqa: E402
from robot_ik.robot import Robot  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("ROBOT_IK_DATA", str(REPO.parent / "shared" / "data")))
DATA = SHARED / "mocap"
OUT = REPO / "benchmarks" / "results" / "retarget_bench.json"

WALKS = ("cmu_131_01_walk_3dsmax.bvh", "cmu_02_01_walk.bvh")
HOP = "cmu_131_03_hop_3dsmax.bvh"
HUMANOIDS = ("g1", "toddlerbot", "op3")
ARM_CASES = (
    ("so101", "cmu_131_01_walk_3dsmax.bvh"),
    ("so101", "cmu_02_01_walk.bvh"),
    ("koch", "cmu_131_01_walk_3dsmax.bvh"),
)
# What the retargeter's figures must become (on every humanoid and clip unless noted).
TARGETS = {
    "planted_foot_median_mmps": 10.0,
    "planted_foot_mean_mmps": 25.0,
    "self_penetration_frames_fraction": 0.01,
    "floor_penetration_frames": 0,
    "floating_frames_fraction": 0.02,
    "limb_direction_mean_deg_walk": 3.0,
    "limb_direction_mean_deg_hop": 4.0,
    "limb_direction_below_gmr": True,
    "fps_g1": 1000.0,
    "fps_ratio_to_gmr": 5.0,
}


def _full(robot: Robot, traj: Any) -> np.ndarray:
    q = np.tile(robot.q_neutral, (traj.num_frames, 1))
    for j, name in enumerate(traj.joint_names):
        q[:, robot.joint(name).qpos_adr] = traj.q[:, j]
    return q


def _max_speed(robot: Robot, Q: np.ndarray, dt: float) -> float:
    """Largest hinge speed between consecutive frames [rad/s]."""
    cols = [jt.qpos_adr for jt in robot.joints if jt.type == "hinge"]
    return float(np.abs(np.diff(Q[:, cols], axis=0)).max() / dt)


def _ours(robot_name: str, clip: str, repeat: int) -> tuple[dict[str, Any], RetargetResult, Any]:
    robot = Robot.load(robot_name)
    mapping = bundled_mapping(robot_name)
    human = HumanMotion.from_motion(read_bvh(DATA / clip))
    cal = calibrate(robot, mapping, human)
    rt = Retargeter(robot, mapping, cal)
    best = None
    for _ in range(repeat):
        res = rt.run(human)
        if best is None or res.report.seconds < best.report.seconds:
            best = res
    assert best is not None
    rep = best.report
    quality = assess(
        human, best.trajectory, robot, mapping, alignment=cal, contacts_recorded=True
    ).as_dict()
    return (
        {
            "frames": rep.frames,
            "seconds": round(rep.seconds, 4),
            "fps": round(rep.fps, 1),
            "target_error_mean_m": round(rep.mean_error_m, 5),
            "target_error_max_m": round(rep.max_error_m, 5),
            "limit_violations": rep.limit_violations,
            "held_foot_skate_mps": round(rep.foot_skate_mps, 5),
            "max_joint_speed_radps": round(
                _max_speed(robot, _full(robot, best.trajectory), human.frame_time), 2
            ),
            "reference": cal.reference,
            "root_scale": round(cal.root_scale, 4),
            "quality": quality,
        },
        best,
        (robot, mapping, cal, human, rt),
    )


def _without_directions(ctx: Any) -> dict[str, Any]:
    """The same case with the limb-direction task off (positions alone), one run: the
    yardstick's figures that the task moves."""
    robot, mapping, cal, human, _ = ctx
    res = Retargeter(robot, mapping, cal, direction_weight=0.0).run(human)
    q = assess(human, res.trajectory, robot, mapping, alignment=cal).as_dict()
    return {
        "direction_weight": 0.0,
        "fps": round(res.report.fps, 1),
        "limb_direction_mean_deg": q["limb_direction"]["mean_deg"],
        "limb_direction_p95_deg": q["limb_direction"]["p95_deg"],
        "limb_direction_kinds": q["limb_direction"]["kinds"],
        "planted_foot_mean_mmps": q["planted_foot"]["mean_mmps"],
        "planted_foot_median_mmps": q["planted_foot"]["median_mmps"],
        "self_collision_frames": q["self_collision"]["frames"],
        "floor_frames_below": q["floor"]["frames_below"],
        "frames_floating": q["floor"]["frames_floating"],
    }


def _direction_floor(
    ctx: Any, *, collisions: bool = False, every: int = 4, steps: int = 20
) -> dict[str, Any]:
    """The limb-direction error the robot's joints can reach [deg]: on every
    ``every``-th frame, ``steps`` damped Gauss-Newton steps of the direction task alone
    (no positions or feet; joint ranges kept; with ``collisions`` also the retargeter's
    self-collision rows), warm-started from the previous sample. A robot whose joint
    ranges (or, with ``collisions``, whose own links) keep it from the person's limb
    directions shows it here; the steps are local, so this is what they reach, not a
    proven bound."""
    robot, mapping, cal, human, rt = ctx
    segs = limb_segments(mapping, human.names)
    ends = [
        tuple((mapping.keypoint(n).frame, mapping.keypoint(n).offset) for n in s.robot)
        for s in segs
    ]
    task = DirectionTask(ends)  # type: ignore[arg-type]
    col = rt.collision_task if collisions else None
    cols = np.array([[human.index(s.human[0]), human.index(s.human[1])] for s in segs])
    U = (human.positions[:, cols[:, 1]] - human.positions[:, cols[:, 0]]) @ cal.A.T
    q = cal.q_ref.copy()
    lo, hi = robot.lower, robot.upper
    angles = []
    for i in range(0, human.num_frames, every):
        task.set_target(U[i])
        for _ in range(steps):
            e, J = task.compute_error(robot, q), task.compute_jacobian(robot, q)
            if col is not None:
                col.column_scale = None
                e = np.concatenate([e, col.compute_error(robot, q)])
                J = np.vstack([J, col.compute_jacobian(robot, q)])
            H = J.T @ J + 1e-3 * np.eye(robot.nv)
            q = np.clip(robot.integrate(q, -np.linalg.solve(H, J.T @ e)), lo, hi)
        e = task.compute_error(robot, q).reshape(-1, 3)  # |n - u| = 2 sin(θ/2)
        angles.append(np.degrees(2.0 * np.arcsin(np.clip(np.linalg.norm(e, axis=1) / 2, 0, 1))))
    A = np.array(angles)
    kinds: dict[str, dict[str, float]] = {}
    for kind in dict.fromkeys(s.kind for s in segs):
        v = A[:, [k for k, s in enumerate(segs) if s.kind == kind]]
        kinds[kind] = {
            "mean_deg": round(float(v.mean()), 2),
            "p95_deg": round(float(np.percentile(v, 95)), 2),
        }
    out: dict[str, Any] = {
        "frames": len(A),
        "mean_deg": round(float(A.mean()), 2),
        "p95_deg": round(float(np.percentile(A, 95)), 2),
        "kinds": kinds,
        "method": (
            f"direction task alone (no positions or feet"
            f"{'; self-collision rows on' if col is not None else ', no collisions'}), "
            f"{steps} damped Gauss-Newton steps per frame, every {every}th frame"
        ),
    }
    if col is not None:
        robot.forward(q)
        out["last_sample_min_pair_distance_m"] = round(float(col.distances(robot)[0].min()), 4)
    return out


def _gmr(robot_name: str, clip: str, repeat: int, ctx: Any) -> dict[str, Any]:
    """GMR on the same clip and robot, scored by the same yardstick."""
    from gmr_peer import GMR_UP, run_gmr

    robot, mapping, _, human, _ = ctx
    motion = read_bvh(DATA / clip)
    best = None
    for _ in range(repeat):
        run = run_gmr(
            robot_name,
            motion,
            robots_dir=SHARED / "robots",
            reference_q=mapping.reference_q,
            human_positions_m=human.positions,
        )
        if best is None or run.seconds < best.seconds:
            best = run
    assert best is not None
    F = best.trajectory.num_frames
    quality = assess(
        human,
        best.trajectory,
        robot,
        mapping,
        alignment=GMR_UP,
        contacts_recorded=False,
        target_errors=False,
    ).as_dict()
    return {
        "frames": F,
        "seconds": round(best.seconds, 4),
        "fps": round(F / best.seconds, 1),
        "reader_max_position_difference_m": best.reader_max_diff_m,
        "rotation_offsets_wxyz": best.offsets,
        "quality": quality,
    }


def _met(row: dict[str, Any]) -> dict[str, Any]:
    """Which targets this package's figures meet on one humanoid case."""
    q = row["robot_ik"]["quality"]
    F = q["frames"]
    pf, fl, ld = q["planted_foot"], q["floor"], q["limb_direction"]
    hop = row["clip"] == HOP
    limb_target = TARGETS["limb_direction_mean_deg_hop" if hop else "limb_direction_mean_deg_walk"]
    out: dict[str, Any] = {
        "planted_foot_median": _le(pf["median_mmps"], TARGETS["planted_foot_median_mmps"]),
        "planted_foot_mean": _le(pf["mean_mmps"], TARGETS["planted_foot_mean_mmps"]),
        "self_penetration": q["self_collision"]["frames"]
        <= TARGETS["self_penetration_frames_fraction"] * F,
        "floor_penetration": fl["frames_below"] <= TARGETS["floor_penetration_frames"],
        "floating": fl["frames_floating"] <= TARGETS["floating_frames_fraction"] * F,
        "limb_direction": _le(ld["mean_deg"], limb_target),
    }
    gmr = row.get("gmr")
    if isinstance(gmr, dict):
        theirs = gmr["quality"]["limb_direction"]["mean_deg"]
        out["limb_direction_below_gmr"] = _le(ld["mean_deg"], theirs)
        out["fps_ratio_to_gmr"] = row["robot_ik"]["fps"] >= TARGETS["fps_ratio_to_gmr"] * gmr["fps"]
    if row["robot"] == "g1":
        out["fps_g1"] = row["robot_ik"]["fps"] >= TARGETS["fps_g1"]
    return out


def _summary(rows: list[dict[str, Any]]) -> dict[str, str]:
    """``{target: "met on N of M cases"}`` over the humanoid cases."""
    out: dict[str, list[bool]] = {}
    for row in rows:
        for k, v in row["targets_met"].items():
            if v is not None:
                out.setdefault(k, []).append(bool(v))
    return {k: f"met on {sum(v)} of {len(v)} cases" for k, v in out.items()}


def _le(value: float | None, bound: float | None) -> bool | None:
    return None if value is None or bound is None else bool(value <= bound)


def _line(row: dict[str, Any]) -> str:
    def fig(part: dict[str, Any]) -> str:
        q = part["quality"]
        return (
            f"{part['fps']:7.0f} fps  limb {q['limb_direction']['mean_deg']}°  "
            f"feet {q['planted_foot']['mean_mmps']}/{q['planted_foot']['median_mmps']} mm/s  "
            f"self {q['self_collision']['frames']}  below {q['floor']['frames_below']}  "
            f"float {q['floor']['frames_floating']}"
        )

    gmr = row.get("gmr")
    text = f"{row['robot']:10s} {row['clip']:28s} ours {fig(row['robot_ik'])}"
    return text + (f"\n{'':39s} GMR  {fig(gmr)}" if isinstance(gmr, dict) else "")


def _mink(
    robot: Robot,
    mapping: Any,
    cal: Any,
    human: HumanMotion,
    res: RetargetResult,
    rt: Retargeter,
    *,
    max_iter: int = 10,
) -> dict[str, Any]:
    import mink

    robot = rt.robot  # the frame reader below reads this robot's MjData
    model = robot.model
    cfg = mink.Configuration(model)
    pos_w = {k: kp.position_weight for k, kp in enumerate(mapping.keypoints)}
    for f in mapping.feet:
        k = mapping.names.index(f.frame)
        pos_w[k] = max(pos_w[k], mapping.contact.weight)
    tasks: list[tuple[int, Any]] = []
    for k, kp in enumerate(mapping.keypoints):
        if pos_w[k] > 0 or kp.orientation_weight > 0:
            kind = robot.frame(kp.frame).kind
            t = mink.FrameTask(
                kp.frame,
                kind,
                position_cost=pos_w[k],
                orientation_cost=kp.orientation_weight,
                lm_damping=1.0,
            )
            tasks.append((k, t))
    posture = mink.PostureTask(model, cost=mapping.posture_weight)
    posture.set_target(cal.q_ref)
    limits = [
        mink.ConfigurationLimit(model),
        mink.VelocityLimit(
            model,
            {jt.name: mapping.velocity_limit for jt in robot.joints if jt.type == "hinge"},
        ),
    ]
    all_tasks = [t for _, t in tasks] + [posture]
    _, R = build_targets(cal, mapping, human.positions, human.rotations)
    P = res.targets  # ours after scaling and contacts: the same goals
    dt = human.frame_time
    F = human.num_frames
    Q = np.zeros((F, robot.nq))
    reached = np.zeros_like(P)
    q0 = cal.q_ref.copy()
    if robot.has_floating_base and res.trajectory.base is not None:
        q0[:7] = res.trajectory.base[0]
    cfg.update(q0)
    get = rt._positions  # the same frame positions reader (from robot.data)

    def err() -> float:
        robot.forward(cfg.q)
        g = get()
        cols = rt._pos_cols
        return float(np.linalg.norm(g[cols] - P[i][cols], axis=-1).mean())

    started = time.perf_counter()
    iters = 0
    for i in range(F):
        for k, t in tasks:
            T = np.eye(4)
            T[:3, :3] = R[i, k]
            T[:3, 3] = P[i, k]
            t.set_target(mink.SE3.from_matrix(T))
        cur = err()
        for _ in range(max_iter):
            v = mink.solve_ik(cfg, all_tasks, dt, "daqp", damping=1e-3, limits=limits)
            cfg.integrate_inplace(v, dt)
            iters += 1
            nxt = err()
            if cur - nxt <= 1e-3:
                break
            cur = nxt
        Q[i] = cfg.q
        robot.forward(cfg.q)
        reached[i] = get()
    seconds = time.perf_counter() - started
    cols = rt._pos_cols
    e = np.linalg.norm(reached[:, cols] - P[:, cols], axis=-1).mean(axis=1)
    lo, hi = robot.lower, robot.upper
    viol = int(np.sum(np.any((Q < lo - 1e-9) | (Q > hi + 1e-9), axis=1)))
    skate = (
        foot_skate(reached, res.contacts, [mapping.names.index(f.frame) for f in mapping.feet], dt)
        if mapping.feet
        else 0.0
    )
    return {
        "frames": F,
        "seconds": round(seconds, 4),
        "fps": round(F / seconds, 1),
        "mean_error_m": round(float(e.mean()), 5),
        "max_error_m": round(float(e.max()), 5),
        "limit_violations": viol,
        "foot_skate_mps": round(skate, 5),
        "iterations_per_frame": round(iters / F, 2),
        "max_joint_speed_radps": round(_max_speed(robot, Q, dt), 2),
    }


def _humanoid_rows(args: argparse.Namespace) -> list[dict[str, Any]]:
    rows = []
    for robot_name in _chosen(HUMANOIDS, args.robots):
        for clip in _chosen((*WALKS, HOP), args.clips):
            ours, _, ctx = _ours(robot_name, clip, args.repeat)
            row: dict[str, Any] = {"robot": robot_name, "clip": clip, "robot_ik": ours}
            row["robot_ik_without_directions"] = _without_directions(ctx)
            row["direction_floor"] = _direction_floor(ctx)
            row["direction_floor_with_collisions"] = _direction_floor(ctx, collisions=True)
            if robot_name not in ("g1", "toddlerbot"):
                row["gmr"] = "GMR has no model of this robot"
            elif not args.no_gmr:
                try:
                    row["gmr"] = _gmr(robot_name, clip, args.repeat, ctx)
                except ImportError as exc:
                    row["gmr"] = f"GMR not installed ({exc}); see the module docstring"
            row["targets_met"] = _met(row)
            rows.append(row)
            print(_line(row), flush=True)
    return rows


def _arm_rows(args: argparse.Namespace) -> list[dict[str, Any]]:
    rows = []
    for robot_name, clip in ARM_CASES:
        if not (_chosen((robot_name,), args.robots) and _chosen((clip,), args.clips)):
            continue
        ours, res, ctx = _ours(robot_name, clip, args.repeat)
        row: dict[str, Any] = {"robot": robot_name, "clip": clip, "robot_ik": ours}
        if not args.no_mink:
            try:
                robot, mapping, cal, human, rt = ctx
                row["mink_same_ik"] = _mink(robot, mapping, cal, human, res, rt)
            except ImportError:
                row["mink_same_ik"] = "mink not installed (.venv/bin/pip install mink)"
        rows.append(row)
        m = row.get("mink_same_ik")
        print(
            f"{robot_name:10s} {clip:28s} ours {ours['fps']:7.0f} fps  "
            f"err {ours['target_error_mean_m'] * 1000:5.1f} mm"
            + (f" | mink {m['fps']:6.0f} fps" if isinstance(m, dict) else ""),
            flush=True,
        )
    return rows


def _chosen(names: tuple[str, ...], wanted: list[str] | None) -> tuple[str, ...]:
    """The names of ``names`` in ``wanted`` (all of them when ``wanted`` is None)."""
    return names if wanted is None else tuple(n for n in names if n in wanted)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the fastest counts")
    ap.add_argument("--no-gmr", action="store_true", help="skip GMR")
    ap.add_argument("--no-mink", action="store_true", help="skip the mink comparison (arms)")
    ap.add_argument(
        "--robots", nargs="+", help="run only these robots (e.g. g1); a subset is not written"
    )
    ap.add_argument("--clips", nargs="+", help="run only these clips (e.g. cmu_02_01_walk.bvh)")
    ap.add_argument("--out", default=None, help=f"results file (default {OUT.name})")
    args = ap.parse_args()
    known = {*HUMANOIDS, *(r for r, _ in ARM_CASES)}, {*WALKS, HOP, *(c for _, c in ARM_CASES)}
    for given, valid, what in ((args.robots, known[0], "robot"), (args.clips, known[1], "clip")):
        bad = sorted(set(given or ()) - valid)
        if bad:
            ap.error(f"unknown {what} {', '.join(bad)}; valid: {', '.join(sorted(valid))}")
    subset = args.robots is not None or args.clips is not None
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # gmr_peer beside this file
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        pinned = True
    except (AttributeError, OSError):
        pinned = False
    humanoids = _humanoid_rows(args)
    arms = _arm_rows(args)
    try:
        load: list[float] | None = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    out = {
        "benchmark": "retarget_bench",
        "targets": TARGETS,
        "yardstick_thresholds": dataclasses.asdict(QualityThresholds()),
        "peer": "GMR itself (its source in ../shared/peers/gmr, converted input: gmr_peer.py)",
        "machine": {
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
            "pinned_to_one_core": pinned,
            "load_average": load,
            "note": "shared machine, loaded by other jobs while measured",
        },
        "targets_met_cases": _summary(humanoids),
        "humanoids": humanoids,
        "arms": arms,
    }
    for k, v in out["targets_met_cases"].items():
        print(f"target {k}: {v}")
    if subset and args.out is None:
        return 0  # a subset never overwrites the full run's results unless asked to
    path = Path(args.out or OUT)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
