"""Balance as an IK limit: CoM Jacobian, the constrained step, CoM over the feet on leans."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from robot_ik import HumanMotion, Retargeter, Robot, bundled_mapping
from robot_ik.errors import InputError
from robot_ik.ik.balance import (
    SupportPolygon,
    balance_step,
    center_of_mass,
    foot_corners,
    sole_geom,
    sole_tilt_rows,
    static_sag,
)
from robot_ik.mocap.motion import motion_from_rotations
from robot_ik.mocap.synthetic import SKELETON
from robot_ik.physics.zmp import PreviewController, cart_table_zmp
from robot_ik.retarget.calibrate import calibrate
from robot_ik.rotations import axis_rotation


@pytest.fixture(scope="module")
def op3() -> Robot:
    return Robot.load("op3")


def test_com_jacobian_matches_finite_differences(op3: Robot) -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = op3.random_q(rng)
        _c, J = center_of_mass(op3, q)
        h = 1e-6
        for i in range(op3.nv):
            dq = np.zeros(op3.nv)
            dq[i] = h
            cp, _ = center_of_mass(op3, op3.integrate(q, dq))
            cm, _ = center_of_mass(op3, op3.integrate(q, -dq))
            np.testing.assert_allclose((cp - cm) / (2 * h), J[:, i], atol=1e-6)
        # The whole-body CoM is the mass-weighted mean of the bodies' centres.
        m = op3.model.body_mass
        mean = (m[:, None] * op3.data.xipos).sum(axis=0) / m.sum()
        np.testing.assert_allclose(center_of_mass(op3, q)[0], mean, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(0, 6), n=st.integers(2, 20))
def test_balance_step_is_the_qp_optimum(seed: int, k: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(n + 3, n))
    e = rng.normal(size=n + 3)
    A = rng.normal(size=(k, n))
    b = 0.3 * rng.normal(size=k) + 0.1
    lo, hi = -rng.uniform(0.05, 1.0, n), rng.uniform(0.05, 1.0, n)
    lo[0], hi[0] = -np.inf, np.inf
    cost = np.full(n, 1e-2)
    x = balance_step(J, e, A, b, lower=lo, upper=hi, cost=cost)
    H, g = J.T @ J + np.diag(cost), J.T @ e
    f = lambda v: 0.5 * v @ H @ v + g @ v  # noqa: E731
    ref = minimize(
        lambda v: (f(v), H @ v + g),
        np.zeros(n),
        jac=True,
        method="SLSQP",
        bounds=[
            (None if not np.isfinite(a) else a, None if not np.isfinite(z) else z)
            for a, z in zip(lo, hi, strict=True)
        ],
        constraints=[{"type": "ineq", "fun": lambda v: b - A @ v}] if k else [],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert np.all(x >= lo) and np.all(x <= hi)
    if k == 0 or (A @ ref.x - b).max() < 1e-7:  # feasible problem
        assert k == 0 or (A @ x - b).max() < 1e-7
        assert f(x) <= f(ref.x) + 1e-7 * max(1.0, abs(f(ref.x)))


def test_support_polygon_hull_and_projection() -> None:
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.2, 0.9]])
    poly = SupportPolygon.hull(pts)
    assert len(poly.vertices) == 4
    assert poly.distance_inside([0.5, 0.5]) == pytest.approx(0.5)
    assert poly.distance_inside([2.0, 0.5]) == pytest.approx(-1.0)
    np.testing.assert_allclose(poly.project([2.0, 0.5], margin=0.1), [0.9, 0.5])
    with pytest.raises(InputError, match="3 corners not on a line"):
        SupportPolygon.hull([[0, 0], [1, 1], [2, 2]])


def lean_motion(forward: float, side: float, *, frames: int = 24) -> HumanMotion:
    """A standing human leaning from the ankles by ``forward`` and ``side`` [rad], feet flat,
    after a frame upright (the calibration reference)."""
    names = tuple(j[0] for j in SKELETON)
    index = {n: i for i, n in enumerate(names)}
    parents = [(-1 if p is None else index[p]) for _, p, _ in SKELETON]
    offsets = np.array([o for _, _, o in SKELETON])
    s = np.clip(np.arange(frames) / (frames / 2), 0.0, 1.0)
    a, b = forward * s, side * s
    rot = np.tile(np.eye(3), (frames, len(names), 1, 1))
    for side_name in ("Left", "Right"):
        rot[:, index[f"{side_name}UpLeg"]] = axis_rotation("z", b) @ axis_rotation("x", a)
        rot[:, index[f"{side_name}Foot"]] = axis_rotation("x", -a) @ axis_rotation("z", -b)
    rot[:, index["Spine"]] = axis_rotation("x", a * 0.0)
    leg = 0.83
    root = np.zeros((frames, 3))
    root[:, 2] = leg * np.sin(a)
    root[:, 0] = leg * np.sin(b)
    root[:, 1] = 0.11 + leg * np.cos(a) * np.cos(b)
    m = motion_from_rotations(
        joint_names=names,
        parents=parents,
        offsets=offsets,
        root_positions=root,
        local_rotations=rot,
        frame_time=1 / 30,
        order="ZXY",
        end_site=[n.endswith("_End") for n in names],
    )
    return HumanMotion.from_motion(m)


@settings(max_examples=6, deadline=None)
@given(
    forward=st.floats(0.15, 0.45),
    side=st.floats(-0.25, 0.25),
)
def test_balance_keeps_the_com_inside_the_support_polygon(
    op3: Robot, forward: float, side: float
) -> None:
    mapping = bundled_mapping("op3")
    human = lean_motion(forward, side)
    cal = calibrate(op3, mapping, human, reference=0)
    rt = Retargeter(op3, mapping, cal, balance="com")
    res = rt.run(human)
    hook = rt._balance
    assert hook is not None
    Q = res.trajectory.configurations(op3)
    for q in Q:
        op3.forward(q)
        poly = hook.polygon()
        if poly is None:
            continue
        c, _ = center_of_mass(op3, q)
        assert poly.distance_inside(c[:2]) >= hook.margin - 2e-3


def test_plain_lean_puts_the_com_outside_and_balance_brings_it_back(op3: Robot) -> None:
    mapping = bundled_mapping("op3")
    human = lean_motion(0.45, 0.0)
    cal = calibrate(op3, mapping, human, reference=0)
    out = []
    for bal in (None, "com"):
        rt = Retargeter(op3, mapping, cal, balance=bal)
        res = rt.run(human)
        q = res.trajectory.configurations(op3)[-1]
        op3.forward(q)
        from robot_ik.retarget.balance import BalanceHook

        poly = BalanceHook(op3, mapping, "com").polygon()
        assert poly is not None
        out.append(poly.distance_inside(center_of_mass(op3, q)[0][:2]))
    assert out[0] < 0.0 < out[1]


def test_zmp_balance_is_offline_only(op3: Robot) -> None:
    mapping = bundled_mapping("op3")
    human = lean_motion(0.2, 0.0)
    cal = calibrate(op3, mapping, human, reference=0)
    rt = Retargeter(op3, mapping, cal, balance="zmp")
    with pytest.raises(InputError, match="balance 'zmp' needs the whole clip"):
        rt.step(human.positions[0], human.rotations[0] if human.rotations is not None else None)
    with pytest.raises(InputError, match="unknown balance 'zpm'; balances: com, zmp"):
        Retargeter(op3, mapping, cal, balance="zpm")


def test_preview_control_tracks_a_zmp_step() -> None:
    dt, z_c = 0.01, 0.2
    ctrl = PreviewController.design(dt, z_c)
    ref = np.zeros((400, 2))
    ref[100:, 0] = 0.05
    com, zmp = ctrl.track(ref)
    np.testing.assert_allclose(zmp, cart_table_zmp(com, dt, z_c)[:, :], atol=2e-3)
    assert abs(zmp[-1, 0] - 0.05) < 1e-4 and abs(com[-1, 0] - 0.05) < 1e-4
    # The preview starts moving before the step arrives (it sees it coming).
    assert 0.0 < zmp[95, 0] < 0.01
    assert np.abs(zmp - ref)[200:].max() < 1e-3


def test_live_teleop_targeter_keeps_the_com_over_the_feet(op3: Robot) -> None:
    """``teleop --balance com``: the live retargeter of the teleop loop balances too."""
    from robot_ik.retarget.balance import BalanceHook
    from robot_ik.rotations import matrix_to_quat
    from robot_ik.stream.frame import StreamFrame
    from robot_ik.teleop.stream_targeter import StreamTargeter

    mapping = bundled_mapping("op3")
    human = lean_motion(0.45, 0.0)
    cal = calibrate(op3, mapping, human, reference=0)
    with pytest.raises(InputError, match="zmp needs the whole clip"):
        StreamTargeter(op3.copy(), mapping, calibration=cal, balance="zmp")
    inside = []
    for bal in (None, "com"):
        targeter = StreamTargeter(op3.copy(), mapping, calibration=cal, balance=bal)
        q = op3.q_neutral
        for k in range(human.positions.shape[0]):
            assert human.rotations is not None
            quats = matrix_to_quat(human.rotations[k])
            frame = StreamFrame.from_points(
                dict(zip(human.names, human.positions[k], strict=True)),
                quaternions=dict(zip(human.names, quats, strict=True)),
                seq=k,
                timestamp=k * human.frame_time,
            )
            q, _ = targeter(frame, q)
        op3.forward(q)
        poly = BalanceHook(op3, mapping, "com").polygon()
        assert poly is not None
        inside.append(poly.distance_inside(center_of_mass(op3, q)[0][:2]))
    assert inside[0] < 0.0 < inside[1]


# ---------------------------------------------------------------- planted soles, servo sag
def _standing(robot: Robot) -> np.ndarray:
    """The robot's mapping reference pose with its soles on the floor."""
    from robot_ik.retarget.balance import BalanceHook

    mapping = bundled_mapping(robot.name)
    q = robot.names_to_q(mapping.reference_q, robot.q_neutral)
    robot.forward(q)
    hook = BalanceHook(robot, mapping, "com")
    low = min(float(foot_corners(robot, [b])[:, 2].min()) for b in hook.feet)
    q[2] -= low
    return q


def test_sole_tilt_jacobian_matches_finite_differences(op3: Robot) -> None:
    rng = np.random.default_rng(5)
    g = sole_geom(op3, op3.frame("l_foot").body_id)
    for _ in range(4):
        q = op3.random_q(rng)
        op3.forward(q)
        _e, J = sole_tilt_rows(op3, g)
        h = 1e-6
        for i in range(op3.nv):
            dq = np.zeros(op3.nv)
            dq[i] = h
            op3.forward(op3.integrate(q, dq))
            ep, _ = sole_tilt_rows(op3, g)
            op3.forward(op3.integrate(q, -dq))
            em, _ = sole_tilt_rows(op3, g)
            np.testing.assert_allclose((ep - em) / (2 * h), J[:, i], atol=1e-5)


@settings(max_examples=8, deadline=None)
@given(pitch=st.floats(-0.25, 0.25), roll=st.floats(-0.2, 0.2))
@example(pitch=-0.25, roll=0.125)  # found by hypothesis: a 1.2 degree tilt was left
@example(pitch=0.125, roll=-0.125)  # found by hypothesis: a tilted sole traded for CoM
@example(pitch=-0.15625, roll=-0.125)  # found by hypothesis: the foot 1.4 cm off its pin
def test_a_planted_sole_is_laid_flat_and_stays_put(op3: Robot, pitch: float, roll: float) -> None:
    """A planted foot tilted by its ankle (as an IK trading the sole against the legs'
    keypoints leaves it) comes out flat on the floor, where it was."""
    from robot_ik.ik import PositionTask, build_problem
    from robot_ik.retarget.balance import BalanceHook

    mapping = bundled_mapping("op3")
    q = _standing(op3)
    q[op3.joint("l_ank_pitch").qpos_adr] += pitch
    q[op3.joint("l_ank_roll").qpos_adr] += roll
    q = op3.clip_to_limits(q)
    op3.forward(q)
    hook = BalanceHook(op3, mapping, "com")
    sole = hook.soles[0]
    assert mapping.feet[0].side == "left"
    site = op3.frame("l_foot").id
    where = op3.data.site_xpos[site].copy()
    tilt0 = np.linalg.norm(sole_tilt_rows(op3, sole)[0])
    problem = build_problem(op3, [PositionTask("l_foot", where, weight=10.0)], q0=q)
    out = hook.apply(problem, q, q_prev=None, speed_box=None, planted=[True, False])
    op3.forward(out)
    tilt = float(np.linalg.norm(sole_tilt_rows(op3, sole)[0]))
    assert tilt < 0.0087 or tilt < 0.05 * tilt0  # under 0.5° (or 20 times flatter)
    assert np.linalg.norm(op3.data.site_xpos[site] - where) < 0.01


@pytest.fixture(scope="module")
def toddlerbot_slow():
    """ToddlerBot, and the slow clip (stand, sway, reach, squat) retargeted with balance com
    and the servo map's speed limits, as ``retarget --balance com`` does."""
    from robot_ik.mocap.synthetic import balance_motion
    from robot_ik.physics.scene import servo_models
    from robot_ik.physics.servos import speed_limits

    robot = Robot.load("toddlerbot")
    mapping = bundled_mapping("toddlerbot")
    human = HumanMotion.from_motion(balance_motion())
    cal = calibrate(robot, mapping, human, reference=0)
    names = [j.name for j in robot.joints if j.type in ("hinge", "slide")]
    speeds = speed_limits(names, servo_models("toddlerbot"), default=mapping.velocity_limit)
    rt = Retargeter(robot, mapping, cal, velocity_limit=speeds, balance="com")
    return robot, rt, rt.run(human).trajectory


def test_static_sag_predicts_where_the_simulated_servos_hold_the_robot(toddlerbot_slow) -> None:
    """The slow clip mid-reach, held still: the CoM of :func:`static_sag`'s pose is where
    MuJoCo's servo-driven robot settles (within a third of the sag), and with rigid joints
    nothing sags."""
    from robot_ik.physics import simulate
    from robot_ik.physics.scene import servo_stiffness
    from robot_ik.retarget.trajectory import Trajectory

    robot, rt, traj = toddlerbot_slow
    i = int(np.searchsorted(traj.timestamps, 5.0))  # arms going forward, chest leaning
    held = Trajectory(
        timestamps=np.array([0.0, 2.0]),
        joint_names=traj.joint_names,
        q=np.repeat(traj.q[i : i + 1], 2, axis=0),
        robot="toddlerbot",
        base=np.repeat(traj.base[i : i + 1], 2, axis=0),
    )
    q = held.configurations(robot)[0]
    soles = rt._balance.soles
    k = servo_stiffness(robot)
    rigid = static_sag(robot, q, stiffness=np.full(robot.nv, np.inf), support=soles)
    np.testing.assert_allclose(rigid, q, atol=1e-5)  # [m, rad]: the stiff penalties only
    c0 = center_of_mass(robot, q)[0]
    predicted = center_of_mass(robot, static_sag(robot, q, stiffness=k, support=soles))[0]
    sim = simulate(robot, held)
    assert not sim.report.fell
    settled = center_of_mass(robot, sim.q_sim[-1])[0]
    sag_sim, sag_pred = settled[0] - c0[0], predicted[0] - c0[0]
    assert sag_sim > 0.01  # the servos give way: the robot leans further forward
    assert abs(sag_pred - sag_sim) < sag_sim / 3


def test_toddlerbot_slow_clip_plays_without_a_fall_under_balance_com(toddlerbot_slow) -> None:
    """Regression: ToddlerBot fell forward at 5.97 s (the reach) of the slow clip under
    balance com: the commanded CoM was 2 cm inside the toes, but the servos sagged under the
    leaning trunk and carried it over them. The sagged CoM is now what is kept inside."""
    from robot_ik.physics import simulate

    robot, _rt, traj = toddlerbot_slow
    report = simulate(robot, traj, until_fall=True).report
    assert not report.fell, report.summary
    assert report.duration_s == pytest.approx(traj.timestamps[-1], abs=0.02)


def test_zmp_plan_support_is_the_planted_soles_laid_flat(op3: Robot) -> None:
    """The plan's support of a tilted planted foot is its whole footprint, not its edge, and
    a foot that is not planted is not part of it."""
    from robot_ik.retarget.balance import BalanceHook

    mapping = bundled_mapping("op3")
    q = _standing(op3)
    q[op3.joint("l_ank_roll").qpos_adr] += 0.3
    op3.forward(q)
    hook = BalanceHook(op3, mapping, "zmp")
    g = hook.soles[0]
    lx, ly = sorted(op3.model.geom_size[g])[1:]
    left = hook._planted_polygon([True, False])
    assert left is not None
    v = left.vertices
    x, y = v[:, 0], v[:, 1]
    area = 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))  # shoelace
    assert area == pytest.approx(4 * lx * ly, rel=1e-6)
    assert left.distance_inside(op3.data.geom_xpos[g, :2]) > 0.0
    assert left.distance_inside(op3.data.geom_xpos[hook.soles[1], :2]) < 0.0
    assert hook._planted_polygon([False, False]) is None


def test_com_out_of_reach_in_one_frame_is_brought_as_far_in_as_the_speed_allows(
    op3: Robot,
) -> None:
    """Regression: when the support shrank to one foot in a frame and no step inside the
    speed box reached it, the constrained step fell back to no balancing at all."""
    from robot_ik.ik import PositionTask, build_problem
    from robot_ik.retarget.balance import BalanceHook

    mapping = bundled_mapping("op3")
    q = _standing(op3)
    op3.forward(q)
    hook = BalanceHook(op3, mapping, "com", compliance=False, flat_feet=False)
    # Lift the right foot 3 cm: the support is the left sole alone, the CoM between the feet.
    q[op3.joint("r_hip_pitch").qpos_adr] += 0.2
    q[op3.joint("r_knee").qpos_adr] -= 0.4
    q[op3.joint("r_ank_pitch").qpos_adr] += 0.2
    q = op3.clip_to_limits(q)
    op3.forward(q)
    poly = hook.polygon()
    assert poly is not None
    before = poly.distance_inside(center_of_mass(op3, q)[0][:2])
    assert before < -0.01
    site = op3.frame("l_foot").id
    problem = build_problem(
        op3, [PositionTask("l_foot", op3.data.site_xpos[site].copy(), weight=10.0)], q0=q
    )
    out = hook.apply(problem, q, q_prev=q, speed_box=0.01)  # 0.01 rad per joint at most
    after = poly.distance_inside(center_of_mass(op3, out)[0][:2])
    assert after > before + 0.002
    sq = [jt.qpos_adr for jt in op3.joints if jt.type == "hinge"]
    assert np.abs(out[sq] - q[sq]).max() <= 0.01 + 1e-9
