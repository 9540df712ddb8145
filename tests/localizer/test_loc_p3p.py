import numpy as np

from host.localizer import p3p
from host.localizer.board import THESIS_BOARD
from host.localizer.intrinsics import THESIS_INTRINSICS

from loc_synth import random_rotation


def _random_problem(n, seed):
    rng = np.random.default_rng(seed)
    R = np.stack([random_rotation(rng) for _ in range(n)])
    X = np.c_[rng.uniform(-0.3, 0.3, (3 * n, 2)), np.ones(3 * n)].reshape(n, 3, 3)
    X *= rng.uniform(800, 5000, (n, 3, 1))
    C = rng.normal(size=(n, 3)) * 1000
    W = np.einsum("nji,nkj->nki", R, X) + C[:, None]
    b = X / np.linalg.norm(X, axis=-1, keepdims=True)
    return R, C, W, b, X


def test_true_root_always_among_candidates():
    R, C, W, b, X = _random_problem(3000, 0)
    out = p3p.p3p(W, b)
    err = np.linalg.norm(out["position"] - C[:, None], axis=-1)
    best = np.nanmin(err, axis=1)
    assert np.all(best < 1e-4), best.max()
    k = np.nanargmin(err, axis=1)
    i = np.arange(len(C))
    assert np.abs(out["rotation"][i, k] - R).max() < 1e-8
    # distances solve Eq. 3.3 for the true root
    assert np.abs(out["dist"][i, k] - np.linalg.norm(X, axis=-1)).max() < 1e-4
    # multi-root problems do occur and are all found (up to 4 real roots)
    nroots = out["valid"].sum(axis=1)
    assert nroots.max() == 4 and np.mean(nroots >= 2) > 0.3


def test_every_candidate_reproduces_the_visual_angles():
    R, C, W, b, _ = _random_problem(500, 1)
    out = p3p.p3p(W, b)
    for n, m in zip(*np.nonzero(out["valid"])):
        Rm, Cm = out["rotation"][n, m], out["position"][n, m]
        assert abs(np.linalg.det(Rm) - 1) < 1e-9
        Xc = (W[n] - Cm) @ Rm.T
        assert np.all(Xc[:, 2] > 0)           # in front of the camera
        bb = Xc / np.linalg.norm(Xc, axis=1, keepdims=True)
        assert np.abs(bb - b[n]).max() < 1e-6   # same rays, not only the same angles


def test_quartic_has_the_true_ratio_as_root():
    R, C, W, b, X = _random_problem(200, 2)
    s = np.linalg.norm(X, axis=-1)
    coef = p3p.grunert_coefficients(p3p.side_lengths(W), p3p.visual_cosines(b))
    v = s[:, 2] / s[:, 0]
    val = np.array([np.polyval(c, x) for c, x in zip(coef, v)])
    assert np.abs(val / np.abs(coef).max(axis=1)).max() < 1e-9


def test_mirror_point_rejected_by_ray_handedness():
    R, C, W, b, X = _random_problem(300, 3)
    s = np.linalg.norm(X, axis=-1)[:, None, :]
    pp, pm = p3p.trilaterate(W, s)
    # the two trilateration points are mirror images through the landmark plane ...
    n = np.cross(W[:, 1] - W[:, 0], W[:, 2] - W[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    hp = np.einsum("ni,ni->n", pp[:, 0] - W[:, 0], n)
    hm = np.einsum("ni,ni->n", pm[:, 0] - W[:, 0], n)
    assert np.allclose(hp, -hm, atol=1e-6)
    # ... both at the right distances, and exactly one of them is the camera
    for P in (pp, pm):
        assert np.allclose(np.linalg.norm(W - P, axis=-1), s[:, 0], rtol=1e-9, atol=1e-6)
    truth_plus = np.linalg.norm(pp[:, 0] - C, axis=1) < 1e-6
    truth_minus = np.linalg.norm(pm[:, 0] - C, axis=1) < 1e-6
    assert np.all(truth_plus ^ truth_minus)
    assert truth_plus.any() and truth_minus.any()   # both branches exercised
    chosen = p3p.select_mirror(W, b, pp, pm)
    assert np.linalg.norm(chosen[:, 0] - C, axis=1).max() < 1e-6


def test_optical_axis_eq_3_12_matches_rotation():
    R, C, W, b, X = _random_problem(300, 4)
    s = np.linalg.norm(X, axis=-1)[:, None, :]
    axis = p3p.optical_axis_312(W, b, s, C[:, None])[:, 0]
    assert np.abs(axis - R[:, 2]).max() < 1e-8


def test_board_triples_from_thesis_camera():
    # landmarks 1, 5, 9 on circle 2 seen from the 3 m pose of Table 3.3
    from host.localizer.error_analysis import true_pose
    R, C = true_pose(3.0)
    W = THESIS_BOARD.world(THESIS_BOARD.group(2, 1, 3))
    b = THESIS_INTRINSICS.bearings(THESIS_INTRINSICS.project((W - C) @ R.T))
    out = p3p.p3p(W[None], b[None])
    err = np.linalg.norm(out["position"][0] - C, axis=1)
    assert np.nanmin(err) < 1e-5


def test_degenerate_triangle_gives_no_roots_not_exceptions():
    W = np.array([[[0, 0, 0], [100, 0, 0], [200, 0, 0]]], float)   # collinear
    b = np.array([[[0, 0, 1], [0.1, 0, 1], [0.2, 0, 1]]], float)
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    with np.errstate(all="ignore"):
        out = p3p.p3p(W, b)
    assert out["valid"].shape == (1, 4)
    for m in np.nonzero(out["valid"][0])[0]:
        assert np.isfinite(out["position"][0, m]).all()
