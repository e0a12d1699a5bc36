"""The temporal parts of a style prior: the latent linear dynamics and the matching of
tracked points, their rows in a StyleTask, their files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_ik_style import CHAIN, FIGURE

from robot_ik import Robot
from robot_ik.errors import InputError
from robot_ik.ik import StylePrior, StyleTask
from robot_ik.ik.style import advance_tasks, observe_tasks

MATCH_FRAMES = ("root", "hand", "lower")  # the figure's "head" and two "hands"


def _linear_system(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random stable ``A`` (4, 4) (spectral radius 0.97) and offset ``b`` (4,) [rad]."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(4, 4))
    A *= 0.97 / max(abs(np.linalg.eigvals(A)))
    return A, 0.05 * rng.normal(size=4)


def _chain_clips(robot: Robot, A: np.ndarray, b: np.ndarray, seed: int) -> list[np.ndarray]:
    """Noise-free trajectories ``q_t = A q_{t-1} + b`` of the chain from random starts."""
    rng = np.random.default_rng(seed)
    clips = []
    for _ in range(4):
        q = rng.uniform(-1.0, 1.0, 4)
        traj = []
        for _ in range(40):
            traj.append(q)
            q = A @ q + b
        clips.append(np.array(traj))
    return clips


def _figure_walk(robot: Robot, n: int, seed: int = 0) -> np.ndarray:
    """A smooth trajectory of the figure: the phase of :func:`_figure_examples` in time."""
    rng = np.random.default_rng(seed)
    out = []
    for t in range(n):
        s = np.sin(0.15 * t)
        dq = np.zeros(robot.nv)
        dq[:3] = [0.01 * t, 0.0, 0.9 + 0.05 * s]
        dq[3:6] = [0.1 * s, 0.05, 0.0]
        dq[6:9] = [0.4 * s, 0.6 * np.cos(0.15 * t) + 0.2, -0.3 * s]
        dq[9] = 0.8 + 0.5 * s
        dq += 0.01 * rng.normal(size=robot.nv)
        out.append(robot.integrate(robot.q_neutral, dq))
    return np.array(out)


def _temporal_prior(robot: Robot) -> StylePrior:
    walk = _figure_walk(robot, 120)
    return StylePrior.fit(
        [walk[:60], walk[60:]],
        robot=robot,
        method="pca",
        dynamics_order=2,
        frame_step=2,
        process_noise=1e-4,
        match_frames=MATCH_FRAMES,
        match_lags=(1, 3),
        match_k=3,
    )


def _points(robot: Robot, q: np.ndarray) -> np.ndarray:
    return np.array([robot.frame_pose(q, f)[0] for f in MATCH_FRAMES])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_dynamics_recover_a_known_linear_system(seed: int) -> None:
    """Noise-free trajectories of ``q_t = A q_{t-1} + b``: the fitted order-1 dynamics
    predict every next pose exactly, and order 2 at a stride of 2 frames, from the frames
    4 and 2 before, the frame two ahead of a clip's frame."""
    robot = Robot.from_xml_string(CHAIN)
    A, b = _linear_system(seed)
    clips = _chain_clips(robot, A, b, seed)
    one = StylePrior.fit(clips, robot=robot, dynamics_order=1, variance_kept=1.0)
    two = StylePrior.fit(clips, robot=robot, dynamics_order=2, frame_step=2, variance_kept=1.0)
    ref = one.reference
    q = clips[0][5]
    assert np.allclose(one.predict(robot, [q]) + ref, A @ q + b, atol=1e-6)
    c = clips[1]
    assert np.allclose(two.predict(robot, [c[3], c[5]]) + ref, c[7], atol=1e-6)
    assert np.allclose(c[7], A @ (A @ c[5] + b) + b)


def test_style_task_with_dynamics_and_matching_jacobian_matches_finite_differences() -> None:
    robot = Robot.from_xml_string(FIGURE)
    prior = _temporal_prior(robot)
    task = StyleTask(prior, weight=0.3, dynamics_weight=0.7, match_weight=2.0)
    walk = _figure_walk(robot, 10, seed=3)
    for q in walk[:3]:
        task.observe(_points(robot, q))
        task.advance(robot, q)
    task.observe(_points(robot, walk[3]))
    n = prior.residual_dim
    assert task.dim == n + prior._dynamics.dim + prior.num_features  # type: ignore[union-attr]
    q = robot.integrate(walk[3], np.random.default_rng(4).normal(size=robot.nv) * 0.05)
    e, J = task.compute_error(robot, q), task.compute_jacobian(robot, q)
    assert np.abs(e[n:]).max() > 0.01  # the temporal rows are live
    h = 1e-6
    for i in range(robot.nv):
        d = np.zeros(robot.nv)
        d[i] = h
        col = (
            task.compute_error(robot, robot.integrate(q, d))
            - task.compute_error(robot, robot.integrate(q, -d))
        ) / (2 * h)
        assert np.abs(col - J[:, i]).max() < 1e-5 * max(1.0, np.abs(J).max())


def test_temporal_rows_are_zero_until_the_history_is_there_and_after_reset() -> None:
    robot = Robot.from_xml_string(FIGURE)
    prior = _temporal_prior(robot)
    task = StyleTask(prior, weight=1.0)
    static = StyleTask(prior, weight=1.0, dynamics_weight=0.0, match_weight=0.0)
    n = prior.residual_dim
    q = _figure_walk(robot, 3)[2]
    assert static.dim == n
    assert np.abs(task.compute_error(robot, q)[n:]).max() == 0.0
    advance_tasks([task], robot, q)  # one frame: an order-2 model still waits
    observe_tasks([task], _points(robot, q))
    e = task.compute_error(robot, q)
    dyn = prior._dynamics.dim  # type: ignore[union-attr]
    assert np.abs(e[n : n + dyn]).max() == 0.0 and np.abs(e[n + dyn :]).max() > 0.0
    advance_tasks([task], robot, q)
    assert np.abs(task.compute_error(robot, q)[n : n + dyn]).max() > 0.0
    task.reset()
    assert np.abs(task.compute_error(robot, q)[n:]).max() == 0.0
    assert np.array_equal(static.compute_error(robot, q), task.compute_error(robot, q)[:n])


@settings(max_examples=20, deadline=None)
@given(t=st.integers(0, 59))
def test_matching_with_one_neighbour_returns_the_examples_own_pose(t: int) -> None:
    """The tracked points of an example frame and its history (with k = 1) match that
    example itself: ŷ is its features."""
    robot = Robot.from_xml_string(FIGURE)
    walk = _figure_walk(robot, 60)
    prior = StylePrior.fit(
        walk, robot=robot, match_frames=MATCH_FRAMES, match_lags=(1, 3), match_k=1
    )
    hist = [_points(robot, walk[max(t - g, 0)]) for g in (3, 2, 1, 0)]
    assert np.allclose(prior.match_pose(hist), prior.features(robot, walk[t]))


def test_temporal_prior_save_load_round_trip(tmp_path: Path) -> None:
    robot = Robot.from_xml_string(FIGURE)
    prior = _temporal_prior(robot)
    back = StylePrior.load(prior.save(tmp_path / "t.npz"))
    assert (back.dynamics_order, back.dynamics_step) == (2, 2)
    assert back.match_frames == MATCH_FRAMES
    walk = _figure_walk(robot, 6, seed=9)
    hist = [_points(robot, q) for q in walk]
    assert np.array_equal(back.predict(robot, walk[:2]), prior.predict(robot, walk[:2]))
    assert np.array_equal(back.match_pose(hist), prior.match_pose(hist))
    a, b = StyleTask(prior), StyleTask(back)
    for task in (a, b):
        for q in walk[:4]:
            task.observe(_points(robot, q))
            task.advance(robot, q)
    assert np.allclose(a.compute_error(robot, walk[5]), b.compute_error(robot, walk[5]))
    static = StylePrior.load(StylePrior.fit(walk, robot=robot).save(tmp_path / "s.npz"))
    assert static.dynamics_order == 0 and static.match_frames == ()


def test_bad_temporal_input_is_refused() -> None:
    robot = Robot.from_xml_string(FIGURE)
    walk = _figure_walk(robot, 30)
    with pytest.raises(InputError, match="need more than"):
        StylePrior.fit(walk[:8], robot=robot, dynamics_order=2, frame_step=2)
    with pytest.raises(InputError, match="order and step must be >= 1"):
        StylePrior.fit(walk, robot=robot, dynamics_order=1, frame_step=0)
    with pytest.raises(InputError, match="head and two hands"):
        StylePrior.fit(walk, robot=robot, match_frames=("root", "hand"))
    static = StylePrior.fit(walk, robot=robot)
    with pytest.raises(InputError, match="no dynamics"):
        static.predict(robot, walk[:2])
    with pytest.raises(InputError, match="no point matching"):
        static.match_pose([np.zeros((3, 3))])
    prior = _temporal_prior(robot)
    with pytest.raises(InputError, match="need 2 previous frames"):
        prior.predict(robot, walk[:1])
    with pytest.raises(InputError, match=r"\(3, 3\) arrays"):
        StyleTask(prior).observe(np.zeros((2, 3)))
    with pytest.raises(InputError, match="NaN or inf"):
        StyleTask(prior).observe(np.full((3, 3), np.nan))
    with pytest.raises(InputError, match="match_weight must be"):
        StyleTask(prior, match_weight=-1.0)


def test_retargeter_sparse_path_feeds_the_matching_and_it_pays(mocap_dir: Path) -> None:
    """The retargeter's sparse path (head and hands only) with a prior of CMU 131_01 and
    its mirror image onto op3: with the prior's point matching (which needs each frame's
    points from the retargeter) the body of the walk 02_01 is nearer its full retarget
    than with the same prior's static part alone, at the default weights (28.6 against
    36.9 mm measured)."""
    from robot_ik.mocap import read_bvh
    from robot_ik.mocap.augment import mirror_motion
    from robot_ik.retarget import HumanMotion, Retargeter, bundled_mapping, calibrate
    from robot_ik.retarget.sparse import MATCH_WEIGHT, sparse_tasks

    robot = Robot.load("op3")
    mapping = bundled_mapping("op3")

    def full(clip: str, mirror: bool = False) -> tuple[np.ndarray, HumanMotion, object]:
        motion = read_bvh(mocap_dir / clip)
        human = HumanMotion.from_motion(mirror_motion(motion) if mirror else motion)
        cal = calibrate(robot, mapping, human)
        return Retargeter(robot, mapping, cal).retarget(human).configurations(robot), human, cal

    train = [full("cmu_131_01_walk_3dsmax.bvh", mirror=m)[0] for m in (False, True)]
    Q, human, cal = full("cmu_02_01_walk.bvh")
    prior = StylePrior.fit(
        train,
        robot=robot,
        variance_kept=0.999,
        match_frames=("head", "l_hand", "r_hand"),
        match_lags=(4, 8, 16),
    )
    errors = {}
    for name, wm in (("static", 0.0), ("matching", MATCH_WEIGHT)):
        tasks = sparse_tasks(robot, cal, prior=prior, match_weight=wm)  # type: ignore[arg-type]
        rt = Retargeter(
            robot, mapping, cal, keypoints=("head", "l_hand", "r_hand"), extra_tasks=tasks
        )  # type: ignore[arg-type]
        S = rt.retarget(human).configurations(robot)
        body = []
        for q, truth in zip(S[40::3], Q[40::3], strict=True):
            robot.forward(q)
            pos = np.array(robot.data.xpos[1:])
            robot.forward(truth)
            body.append(np.linalg.norm(pos - robot.data.xpos[1:], axis=1).mean())
        errors[name] = float(np.mean(body))
    assert errors["matching"] < 0.85 * errors["static"], errors


def test_cli_learn_prior_with_matching_and_sparse_retarget(
    mocap_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """learn-prior --match head,l_hand,r_hand on the full retarget of 131_01, then
    retarget 02_01 --sparse head,hands with it: nearer the full retarget's body than a
    prior learned without --match (29.9 against 34.4 mm measured); a matching prior with
    too few tracked points, and bad lags, are refused with one line."""
    import json

    from robot_ik.cli import main
    from robot_ik.retarget.trajectory import Trajectory

    def run(*args: str) -> int:
        return main([*args, "--json"])

    train, test = (str(mocap_dir / c) for c in ("cmu_131_01_walk_3dsmax.bvh", "cmu_02_01_walk.bvh"))
    full_train, full_test = tmp_path / "train.npz", tmp_path / "test.npz"
    assert run("retarget", train, "--robot", "op3", "--out", str(full_train)) == 0
    assert run("retarget", test, "--robot", "op3", "--out", str(full_test)) == 0
    static, match = tmp_path / "static.npz", tmp_path / "match.npz"
    assert run("learn-prior", str(full_train), "--out", str(static)) == 0
    capsys.readouterr()
    assert (
        run("learn-prior", str(full_train), "--out", str(match), "--match", "head,l_hand,r_hand")
        == 0
    )
    assert json.loads(capsys.readouterr().out)["match_frames"] == "head,l_hand,r_hand"
    robot = Robot.load("op3")
    ref = Trajectory.load(full_test).configurations(robot)
    errors = {}
    for name, prior in (("static", static), ("match", match)):
        out = tmp_path / f"{name}_sparse.npz"
        args = ("retarget", test, "--robot", "op3", "--out", str(out), "--sparse", "head,hands")
        assert run(*args, "--prior", str(prior)) == 0
        Q = Trajectory.load(out).configurations(robot)
        body = []
        for a, b in zip(Q[40::5], ref[40::5], strict=True):
            robot.forward(a)
            pa = np.array(robot.data.xpos[1:])
            robot.forward(b)
            body.append(np.linalg.norm(pa - robot.data.xpos[1:], axis=1).mean())
        errors[name] = float(np.mean(body))
    assert errors["match"] < errors["static"], errors
    capsys.readouterr()
    few = ("retarget", test, "--robot", "op3", "--out", str(tmp_path / "x.npz"), "--end", "5")
    assert run(*few, "--sparse", "head", "--prior", str(match)) == 2
    assert "the prior matches points of frames head, l_hand, r_hand" in capsys.readouterr().err
    bad = ("learn-prior", str(full_train), "--out", str(tmp_path / "y.npz"), "--match", "head")
    assert run(*bad, "--match-lags", "4,x") == 2
    assert "--match-lags must be integers" in capsys.readouterr().err


def test_a_weight_set_to_zero_after_the_problem_is_built_zeroes_its_rows() -> None:
    """Regression: the task's row count followed its weights, so setting match_weight to
    0 after an IK problem had been built made the next solve fail on a buffer of the
    old size (a broadcast error)."""
    from robot_ik.ik import PositionTask, build_problem, solve_problem

    robot = Robot.from_xml_string(FIGURE)
    prior = _temporal_prior(robot)
    task = StyleTask(prior, weight=0.01)
    walk = _figure_walk(robot, 4, seed=2)
    hand = PositionTask("hand", robot.frame_pose(walk[3], "hand")[0])
    prob = build_problem(robot, [hand, task], q0=walk[2])
    for q in walk[:3]:
        task.observe(_points(robot, q))
        task.advance(robot, q)
    dim = task.dim
    task.match_weight = 0.0
    task.dynamics_weight = 0.0
    res = solve_problem(prob, method="dls", max_iter=20)
    assert task.dim == dim and np.isfinite(res.q).all()
    e = task.compute_error(robot, res.q)
    assert np.abs(e[prior.residual_dim :]).max() == 0.0


def _figure_at(robot: Robot, t: float) -> np.ndarray:
    """The figure's pose at time ``t`` [s] of a smooth, noise-free motion."""
    s, c = np.sin(15.0 * t), np.cos(15.0 * t)
    dq = np.zeros(robot.nv)
    dq[:3] = [t, 0.0, 0.9 + 0.05 * s]
    dq[3:6] = [0.1 * s, 0.05, 0.0]
    dq[6:9] = [0.4 * s, 0.6 * c + 0.2, -0.3 * s]
    dq[9] = 0.8 + 0.5 * s
    return robot.integrate(robot.q_neutral, dq)


def _rate_prior(robot: Robot, *, frame_time: float | None) -> StylePrior:
    """A matching prior of the smooth motion sampled every 0.01 s, lags 0.02 and 0.06 s."""
    walk = np.array([_figure_at(robot, 0.01 * k) for k in range(80)])
    return StylePrior.fit(
        walk,
        robot=robot,
        match_frames=MATCH_FRAMES,
        match_lags=(1, 3),
        frame_step=2,
        match_k=3,
        frame_time=frame_time,
    )


def _streamed_rows(
    robot: Robot, prior: StylePrior, period: float, end: float, *, stamped: bool
) -> np.ndarray:
    """The style task's rows at time ``end`` [s] after observing the motion's points
    every ``period`` [s] from 0 (with their timestamps or without)."""
    task = StyleTask(prior)
    for k in range(round(end / period) + 1):
        q = _figure_at(robot, k * period)
        task.observe(_points(robot, q), t=k * period if stamped else None)
    return task.compute_error(robot, _figure_at(robot, end))


@pytest.mark.parametrize("period", [0.005, 0.01, 0.02])
@settings(max_examples=10, deadline=None)
@given(n=st.integers(4, 30))
def test_time_based_lags_see_the_same_window_at_any_stream_rate(period: float, n: int) -> None:
    """With the examples' frame period known, the matching's lags are times: a stream
    of the same motion at 50, 100 or 200 Hz gives the same rows at the same instant."""
    robot = Robot.from_xml_string(FIGURE)
    prior = _rate_prior(robot, frame_time=0.01)
    end = 0.02 * n
    want = _streamed_rows(robot, prior, 0.02, end, stamped=True)
    assert np.allclose(_streamed_rows(robot, prior, period, end, stamped=True), want)


def test_lags_that_count_frames_shift_with_the_stream_rate() -> None:
    """Regression: the lags counted tracked frames, so a 200 Hz stream of a prior meant
    for 50 Hz compared a window a quarter as long; without timestamps they still do."""
    robot = Robot.from_xml_string(FIGURE)
    prior = _rate_prior(robot, frame_time=0.01)
    differ = [
        not np.allclose(
            _streamed_rows(robot, prior, 0.005, 0.02 * n, stamped=False),
            _streamed_rows(robot, prior, 0.02, 0.02 * n, stamped=True),
        )
        for n in range(4, 30)
    ]
    assert sum(differ) >= 5, differ


def test_time_based_lags_survive_save_load_and_refuse_bad_times(tmp_path: Path) -> None:
    robot = Robot.from_xml_string(FIGURE)
    prior = _rate_prior(robot, frame_time=0.01)
    back = StylePrior.load(prior.save(tmp_path / "rate.npz"))
    a = _streamed_rows(robot, prior, 0.005, 0.3, stamped=True)
    assert np.array_equal(_streamed_rows(robot, back, 0.005, 0.3, stamped=True), a)
    hist = [_points(robot, _figure_at(robot, 0.01 * k)) for k in range(3)]
    with pytest.raises(InputError, match="non-decreasing timestamps"):
        prior.match_pose(hist, times=[0.0, 0.02, 0.01])
    with pytest.raises(InputError, match="one per frame"):
        prior.match_pose(hist, times=[0.0, 0.01])
    task = StyleTask(prior)
    task.observe(hist[0], t=0.5)
    with pytest.raises(InputError, match="non-decreasing"):
        task.observe(hist[1], t=0.4)
    with pytest.raises(InputError, match="finite"):
        task.observe(hist[1], t=float("nan"))
    with pytest.raises(InputError, match="frame_time must be a positive number"):
        _rate_prior(robot, frame_time=0.0)


def test_retargeter_gives_the_matching_each_frames_time(
    mocap_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A prior's matching looks its lags back in time: the retargeter hands it each frame's
    time, ``k / rate`` offline and the stamp given to ``step`` live (it counted frames
    before, so a clip at another rate than the examples' compared other windows)."""
    from robot_ik.mocap import read_bvh
    from robot_ik.retarget import HumanMotion, Retargeter, bundled_mapping, calibrate
    from robot_ik.retarget.sparse import TemporalInputs, sparse_tasks

    robot = Robot.load("op3")
    mapping = bundled_mapping("op3")
    human = HumanMotion.from_motion(read_bvh(mocap_dir / "cmu_02_01_walk.bvh"))
    cal = calibrate(robot, mapping, human)
    examples = Retargeter(robot, mapping, cal).retarget(human.slice(0, 60))
    prior = StylePrior.fit(
        examples.configurations(robot), robot=robot, match_frames=("head", "l_hand", "r_hand"),
        match_lags=(2, 4), frame_time=1 / 120,
    )  # fmt: skip
    seen: list[float | None] = []
    original = TemporalInputs.before

    def spy(self: TemporalInputs, targets: np.ndarray, *, t: float | None = None) -> None:
        seen.append(t)
        original(self, targets, t=t)

    monkeypatch.setattr(TemporalInputs, "before", spy)
    tasks = sparse_tasks(robot, cal, prior=prior)  # type: ignore[arg-type]
    rt = Retargeter(robot, mapping, cal, keypoints=("head", "l_hand", "r_hand"), extra_tasks=tasks)
    short = human.slice(0, 12)
    rt.retarget(short)
    dt = human.frame_time
    np.testing.assert_allclose(np.array(seen, dtype=float), dt * np.arange(len(seen)), atol=1e-12)
    assert len(seen) == short.num_frames
    seen.clear()
    rt.reset()
    for k, stamp in enumerate((10.0, 10.02, 10.05)):
        rt.step(human.positions[k], human.rotations[k], t=stamp)
    assert seen == [10.0, 10.02, 10.05]
