"""Style-based IK: the pose priors, their gradients, the StyleTask in the solvers, files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robot_ik import Robot
from robot_ik.errors import InputError, ModelError
from robot_ik.ik import (
    PositionTask,
    PostureTask,
    StylePrior,
    StyleTask,
    build_problem,
    solve,
    solve_problem,
)

CHAIN = """
<mujoco>
  <worldbody>
    <body name="l1">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
      <body name="l2" pos="0.2 0 0">
        <joint name="j2" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        <body name="l3" pos="0.2 0 0">
          <joint name="j3" type="hinge" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
          <body name="l4" pos="0.2 0 0">
            <joint name="j4" type="hinge" axis="0 1 0"/>
            <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
            <site name="tip" pos="0.2 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

FIGURE = """
<mujoco>
  <worldbody>
    <body name="root">
      <freejoint name="root"/>
      <geom type="sphere" size="0.05"/>
      <body name="upper" pos="0 0 0.1">
        <joint name="shoulder" type="ball"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02"/>
        <body name="lower" pos="0.3 0 0">
          <joint name="elbow" type="hinge" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.02"/>
          <site name="hand" pos="0.25 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _figure_examples(robot: Robot, n: int, seed: int = 0) -> np.ndarray:
    """Poses whose shoulder, elbow and base tilt move together along one phase."""
    rng = np.random.default_rng(seed)
    out = []
    for s in rng.uniform(-1.0, 1.0, n):
        dq = np.zeros(robot.nv)
        dq[2] = 0.9 + 0.05 * s
        dq[3:6] = [0.1 * s, 0.05, 0.0]
        dq[6:9] = [0.4 * s, 0.6 * s + 0.2, -0.3 * s]
        dq[9] = 0.8 + 0.5 * s
        dq += 0.02 * rng.normal(size=robot.nv)
        out.append(robot.integrate(robot.q_neutral, dq))
    return np.array(out)


def _fd_gradient(prior: StylePrior, robot: Robot, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    g = np.zeros(robot.nv)
    for i in range(robot.nv):
        d = np.zeros(robot.nv)
        d[i] = h
        g[i] = (
            prior.nll(robot, robot.integrate(q, d)) - prior.nll(robot, robot.integrate(q, -d))
        ) / (2 * h)
    return g


def test_pca_recovers_a_known_covariance() -> None:
    robot = Robot.from_xml_string(CHAIN)
    rng = np.random.default_rng(1)
    W = np.array([[0.5, 0.1], [0.3, -0.4], [-0.2, 0.3], [0.1, 0.2]])
    cov = W @ W.T + 0.01 * np.eye(4)
    mean = np.array([0.2, -0.3, 0.5, 0.1])
    Q = rng.multivariate_normal(mean, cov, size=20000)
    prior = StylePrior.fit(Q, robot=robot, method="pca", n_components=2)
    assert np.linalg.norm(prior.covariance - cov) / np.linalg.norm(cov) < 0.03
    full = StylePrior.fit(Q, robot=robot, method="pca", n_components=4, min_variance=0.0)
    assert np.linalg.norm(full.covariance - np.cov(Q.T, bias=True)) < 1e-10


@pytest.mark.parametrize("method", ["pca", "sgplvm"])
def test_nll_gradient_matches_finite_differences(method: str) -> None:
    robot = Robot.from_xml_string(FIGURE)
    Q = _figure_examples(robot, 60)
    prior = StylePrior.fit(Q, robot=robot, method=method, active=30, max_iter=80)  # type: ignore[arg-type]
    q = robot.integrate(Q[7], np.random.default_rng(2).normal(size=robot.nv) * 0.05)
    g = prior.nll_gradient(robot, q)
    fd = _fd_gradient(prior, robot, q)
    assert np.abs(g - fd).max() <= 1e-4 * max(1.0, np.abs(fd).max())
    assert np.abs(g[:2]).max() == 0.0  # horizontal base position is not style


def test_sgplvm_latent_gradient_matches_finite_differences() -> None:
    """∂L_IK/∂x of the latent solve (the Gauss-Newton steps' gradient) against central
    differences, near an active example and far from all, on a well-conditioned GP (the
    variance ``α + 1/β - kᵀK⁻¹k`` of a fitted toy with a large α loses digits to
    cancellation, which differences of step 1e-6 amplify)."""
    from robot_ik.ik.style import _gp_model

    rng = np.random.default_rng(7)
    M, d, D = 20, 2, 6
    X = rng.normal(size=(M, d))
    Yc = rng.normal(size=(M, D))
    gp = _gp_model(np.zeros(D), X, Yc - Yc.mean(axis=0), np.full(D, 2.0), 1.2, 100.0, 2.0)
    y = 0.7 * rng.normal(size=D)
    h = 1e-6
    for x in (X[4] + 0.05, X.mean(axis=0) + 2.0):
        _, g, _ = gp.cost_grad(x, y)
        fd = np.array(
            [(gp.cost(x + h * e, y) - gp.cost(x - h * e, y)) / (2 * h) for e in np.eye(d)]
        )
        assert np.abs(g - fd).max() <= 1e-6 * max(1.0, np.abs(fd).max())


def test_sgplvm_reused_latent_point_equals_a_fresh_evaluation() -> None:
    """A tracking loop reuses the kernel quantities of its last latent point for the next
    features: the rescored point's residual and cost are those evaluated afresh."""
    from robot_ik.ik.style import _gp_model, _LatentState

    rng = np.random.default_rng(8)
    M, d, D = 20, 2, 6
    X = rng.normal(size=(M, d))
    Yc = rng.normal(size=(M, D))
    gp = _gp_model(np.zeros(D), X, Yc - Yc.mean(axis=0), np.full(D, 2.0), 1.2, 100.0, 2.0)
    state = _LatentState()
    y = 0.5 * rng.normal(size=D)
    for _ in range(5):
        gp.residual(y, state)
        assert state.point is not None
        y = y + 0.05 * rng.normal(size=D)
        again, fresh = gp._rescored(state.point, y), gp._point(state.point.x, y)
        assert np.allclose(again.u, fresh.u, rtol=0, atol=1e-12)
        assert again.L == pytest.approx(fresh.L, rel=1e-12)


def test_sgplvm_latent_solve_descends_and_rests_at_its_minimum() -> None:
    """The damped Gauss-Newton latent solve lowers L_IK to a stationary point, and started
    there it stays (a tracking loop's latent does not wander at a still pose)."""
    from robot_ik.ik.style import _GP

    robot = Robot.from_xml_string(FIGURE)
    Q = _figure_examples(robot, 60)
    prior = StylePrior.fit(Q, robot=robot, method="sgplvm", active=30, max_iter=80)
    gp = prior._model
    assert isinstance(gp, _GP)
    y = prior.features(robot, Q[11]) + 0.02
    start = gp.X[0] + 0.3
    p = gp.argmin(y, start, 200)
    assert p.L < gp.cost(start, y)
    assert np.linalg.norm(gp.cost_grad(p.x, y)[1]) < 1e-4
    again = gp.argmin(y, p.x, 5)
    assert np.array_equal(again.x, p.x) and again.L == p.L


def test_style_task_jacobian_matches_finite_differences() -> None:
    robot = Robot.from_xml_string(FIGURE)
    prior = StylePrior.fit(_figure_examples(robot, 50), robot=robot, method="pca")
    task = StyleTask(prior, weight=0.3)
    q = _figure_examples(robot, 1, seed=5)[0]
    J = task.compute_jacobian(robot, q)
    h = 1e-6
    for i in range(robot.nv):
        d = np.zeros(robot.nv)
        d[i] = h
        col = (
            task.compute_error(robot, robot.integrate(q, d))
            - task.compute_error(robot, robot.integrate(q, -d))
        ) / (2 * h)
        assert np.abs(col - J[:, i]).max() < 1e-6
    # ‖e‖² = 2 w² NLL + const, so Jᵀe is w² ∇NLL
    assert np.allclose(J.T @ task.compute_error(robot, q), 0.09 * prior.nll_gradient(robot, q))


def test_sparse_constraint_with_the_prior_finds_the_example_pose() -> None:
    """One end-effector point on a 4-joint chain: plain IK with a rest posture finds some
    pose; the prior learned from a one-parameter family of poses finds the family's."""
    robot = Robot.from_xml_string(CHAIN)
    a = np.array([0.3, 0.5, -0.8, 0.6])
    b = np.array([0.1, -0.2, 0.4, 0.2])
    rng = np.random.default_rng(3)
    Q = b + rng.uniform(-1.0, 1.0, (200, 1)) * a + 0.01 * rng.normal(size=(200, 4))
    prior = StylePrior.fit(Q, robot=robot, method="pca", n_components=1)
    errs: dict[str, list[float]] = {"plain": [], "style": []}
    for s in (-0.7, -0.2, 0.4, 0.8):
        q_true = b + s * a
        goal = robot.frame_pose(q_true, "tip")[0]
        for name, soft in (
            ("plain", PostureTask(np.zeros(4), weight=0.01)),
            ("style", StyleTask(prior, weight=0.001)),
        ):
            res = solve(robot, [PositionTask("tip", goal), soft], method="dls", max_iter=300)
            errs[name].append(float(np.abs(res.q - q_true).max()))
            assert res.position_error < 5e-3
    assert max(errs["style"]) < 0.05
    assert np.mean(errs["style"]) < 0.3 * np.mean(errs["plain"])


def test_style_task_as_nullspace_secondary_and_in_optimize() -> None:
    robot = Robot.from_xml_string(CHAIN)
    a = np.array([0.3, 0.5, -0.8, 0.6])
    Q = np.outer(np.linspace(-1, 1, 50), a) + 0.01 * np.random.default_rng(4).normal(size=(50, 4))
    prior = StylePrior.fit(Q, robot=robot, method="pca", n_components=1)
    goal = robot.frame_pose(0.5 * a, "tip")[0]
    pos = PositionTask("tip", goal)
    res = solve(
        robot,
        [pos],
        method="nullspace",
        secondary=[StyleTask(prior, weight=0.01)],
        max_iter=300,
        options={"gains": 0.0},
    )
    assert res.position_error < 1e-3
    assert np.abs(res.q - 0.5 * a).max() < 0.05
    opt = solve(robot, [pos, StyleTask(prior, weight=0.01)], method="optimize", max_iter=200)
    assert opt.position_error < 5e-3
    assert np.abs(opt.q - 0.5 * a).max() < 0.05


@pytest.mark.parametrize("method", ["pca", "sgplvm"])
def test_save_load_round_trip(tmp_path: Path, method: str) -> None:
    robot = Robot.from_xml_string(FIGURE)
    Q = _figure_examples(robot, 40)
    prior = StylePrior.fit(Q, robot=robot, method=method, active=20, max_iter=40)  # type: ignore[arg-type]
    back = StylePrior.load(prior.save(tmp_path / "p.npz"))
    assert back.method == method and back.joint_names == prior.joint_names
    for q in Q[:5]:
        assert back.nll(robot, q) == pytest.approx(prior.nll(robot, q), abs=1e-9)


def test_bad_input_is_refused(tmp_path: Path) -> None:
    robot = Robot.from_xml_string(FIGURE)
    chain = Robot.from_xml_string(CHAIN)
    with pytest.raises(InputError, match=r"shape \(F, 12\); got \(5, 3\)"):
        StylePrior.fit(np.zeros((5, 3)), robot=robot)
    with pytest.raises(InputError, match="unknown prior method 'gmm'; methods: pca, sgplvm"):
        StylePrior.fit(_figure_examples(robot, 10), robot=robot, method="gmm")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="free joints cannot be modelled"):
        StylePrior.fit(_figure_examples(robot, 10), robot=robot, joints=["root"])
    bad = np.zeros((4, 4))
    bad[1, 2] = np.nan
    with pytest.raises(InputError, match="NaN or inf"):
        StylePrior.fit(bad, robot=chain)
    prior = StylePrior.fit(np.random.default_rng(0).normal(size=(20, 4)), robot=chain)
    with pytest.raises(Exception, match="unknown joint 'shoulder'"):
        StylePrior.fit(_figure_examples(robot, 10), robot=robot, joints=["shoulder"]).nll(
            chain, np.zeros(4)
        )
    with pytest.raises(InputError, match="a StyleTask needs a StylePrior"):
        StyleTask("prior.npz")  # type: ignore[arg-type]
    (tmp_path / "x.npz").write_bytes(b"not a file")
    with pytest.raises(ModelError, match="cannot read style prior"):
        StylePrior.load(tmp_path / "x.npz")
    np.savez(tmp_path / "y.npz", a=np.zeros(2))
    with pytest.raises(ModelError, match="is not a style prior"):
        StylePrior.load(tmp_path / "y.npz")
    assert np.isfinite(prior.nll(chain, np.zeros(4)))


def test_style_task_in_a_built_problem_moves_only_modelled_dofs() -> None:
    robot = Robot.from_xml_string(FIGURE)
    prior = StylePrior.fit(_figure_examples(robot, 30), robot=robot, joints=["elbow"], base=False)
    prob = build_problem(robot, [StyleTask(prior)])
    assert prob.active_dofs.tolist() == [robot.joint("elbow").dof_adr]
    res = solve_problem(prob, method="dls")
    assert np.isfinite(res.q).all()


def test_cli_learn_prior_and_sparse_retarget(
    mocap_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """learn-prior on a full retarget, then retarget --sparse head,hands with and without
    the prior: both follow the three points; the prior keeps the body nearer the full one."""
    import json

    from robot_ik.cli import main
    from robot_ik.retarget.trajectory import Trajectory

    clip = str(mocap_dir / "cmu_02_01_walk.bvh")
    full, learned = tmp_path / "full.npz", tmp_path / "prior.npz"
    assert main(["retarget", clip, "--robot", "op3", "--out", str(full), "--json"]) == 0
    assert main(["learn-prior", str(full), "--out", str(learned), "--json"]) == 0
    capsys.readouterr()
    robot = Robot.load("op3")
    ref = Trajectory.load(full).configurations(robot)
    errors = {}
    for name, extra in (
        ("plain", []),
        ("prior", ["--prior", str(learned)]),
        ("bundled", ["--prior", "op3_walk"]),
    ):
        out = tmp_path / f"{name}.npz"
        args = ["retarget", clip, "--robot", "op3", "--out", str(out), "--json"]
        assert main([*args, "--sparse", "head,hands", *extra]) == 0
        rep = json.loads(capsys.readouterr().out)
        assert rep["mean_error_m"] < 0.02  # the three points
        Q = Trajectory.load(out).configurations(robot)
        body = []
        for a, b in zip(Q[40::10], ref[40::10], strict=True):
            robot.forward(a)
            pa = np.array(robot.data.xpos[1:])
            robot.forward(b)
            body.append(np.linalg.norm(pa - robot.data.xpos[1:], axis=1).mean())
        errors[name] = float(np.mean(body))
    assert errors["prior"] < 0.8 * errors["plain"]
    assert errors["bundled"] < errors["plain"]


def test_cli_sparse_errors(
    mocap_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from robot_ik.cli import main

    clip = str(mocap_dir / "cmu_02_01_walk.bvh")
    args = ["retarget", clip, "--robot", "op3", "--out", str(tmp_path / "x.npz"), "--end", "5"]
    assert main([*args, "--sparse", "head,tails"]) == 2
    assert "sparse point 'tails' names no keypoint of op3" in capsys.readouterr().err
    assert main([*args, "--prior", "op3_walk"]) == 2
    assert "--prior needs --sparse" in capsys.readouterr().err
    assert main([*args, "--sparse", "head", "--prior", "nope"]) == 2
    assert "unknown bundled prior 'nope'; bundled priors: op3_walk" in capsys.readouterr().err


def test_stream_targeter_tracks_head_and_hands_with_the_bundled_prior(mocap_dir: Path) -> None:
    """The teleop targeter with sparse=head,hands: the points are met, the untracked body
    follows the bundled op3 prior (a walk-like pose, knees bent as in the full retarget)."""
    from robot_ik.ik.style import bundled_prior
    from robot_ik.mocap import read_bvh
    from robot_ik.retarget import HumanMotion, bundled_mapping
    from robot_ik.retarget.calibrate import calibrate
    from robot_ik.retarget.sparse import sparse_frames
    from robot_ik.stream import open_clip
    from robot_ik.teleop.stream_targeter import StreamTargeter

    clip = mocap_dir / "cmu_02_01_walk.bvh"
    robot = Robot.load("op3")
    mapping = bundled_mapping("op3")
    cal = calibrate(robot, mapping, HumanMotion.from_motion(read_bvh(clip)))
    prior = bundled_prior("op3_walk")
    frames = sparse_frames(mapping, "head,hands")
    assert frames == ("head", "l_hand", "r_hand")
    targeter = StreamTargeter(robot, mapping, calibration=cal, sparse=frames, prior=prior)
    source = open_clip(clip)
    q = cal.q_ref.copy()
    errors, nll = [], []
    for k in range(60, 160, 2):
        q, err = targeter(source[k], q)
        errors.append(err)
        nll.append(prior.nll(robot, q))
    assert np.isfinite(q).all() and robot.within_limits(q)
    assert np.mean(errors) < 0.01
    assert np.mean(nll) < prior.nll(robot, cal.q_ref)  # more walk-like than the rest pose


def test_default_style_weight_tracks_held_out_frames_of_a_walk(mocap_dir: Path) -> None:
    """At the default weights of ``sparse_tasks``, a PCA prior of the first part of the
    CMU walk 02_01 (after its T-pose) fills in the body of the later frames from head and
    hands far nearer the full retarget than plain IK's rest-pose posture (0.37x measured;
    0.45x at the weight 0.0005 used before cross-validation chose 0.001)."""
    from robot_ik.mocap import read_bvh
    from robot_ik.retarget import HumanMotion, Retargeter, bundled_mapping, calibrate
    from robot_ik.retarget.sparse import sparse_tasks

    robot = Robot.load("op3")
    mapping = bundled_mapping("op3")
    human = HumanMotion.from_motion(read_bvh(mocap_dir / "cmu_02_01_walk.bvh"))
    cal = calibrate(robot, mapping, human)
    Q = Retargeter(robot, mapping, cal).retarget(human).configurations(robot)
    prior = StylePrior.fit(Q[30:200], robot=robot, method="pca")
    held = Q[200::2]
    points = ("head", "l_hand", "r_hand")
    errors = {}
    for name, soft in (
        ("plain", sparse_tasks(robot, cal)),
        ("style", sparse_tasks(robot, cal, prior=prior)),
    ):
        tasks = [PositionTask(f, np.zeros(3)) for f in points]
        prob = build_problem(robot, [*tasks, *soft], q0=held[0])
        q, body = held[0].copy(), []
        for truth in held:
            for t, f in zip(tasks, points, strict=True):
                t.set_target(robot.frame_pose(truth, f)[0])
            prob.q0 = q
            res = solve_problem(prob, method="dls", max_iter=30, pos_tol=1e-3)
            assert res.position_error < 5e-3
            q = np.array(res.q)
            robot.forward(q)
            pos = np.array(robot.data.xpos[1:])
            robot.forward(truth)
            body.append(np.linalg.norm(pos - robot.data.xpos[1:], axis=1).mean())
        errors[name] = float(np.mean(body))
    assert errors["style"] < 0.6 * errors["plain"]
