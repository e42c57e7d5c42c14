"""conformal_pose.torch.pnp: gradcheck, central differences of the forward solver, failure policy, regions."""
import numpy as np
import pytest
import torch

import conformal_pose as cp
import conformal_pose.torch as cpt
from conftest import assert_rel, duck_arrays
from torch_oracle import objective_gradient, rho

K_LM = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
# gradcheck's central differences against the analytic backward. The forward pose is an LM solution,
# exact only to its stopping test (measured: ~6e-11 in R at N = 4), so a difference step h carries an
# error of about 6e-11 / h: h = 1e-4 px keeps it near 6e-7, under atol, while the truncation error
# (h^2 times the third derivative) stays far below it.
GC = dict(eps=1e-4, atol=1e-6, rtol=1e-4)


def rot(w):
    th = np.linalg.norm(w)
    k = w / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


def scene(B, N, seed=0, noise=2.0, outliers=1):
    """B images of one N-point object (20 cm, ~1 m away), noise in px, `outliers` keypoints off by 15 px
    (in Huber's linear branch at unit covariance)."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(-0.1, 0.1, (N, 3))
    xs, Rs, ts = [], [], []
    for _ in range(B):
        R = rot(rng.normal(size=3) * 0.3)
        t = np.array([0.05, -0.03, 1.0]) + rng.normal(size=3) * 0.02
        x = (K_LM @ (R @ P.T + t[:, None])).T
        x = x[:, :2] / x[:, 2:] + rng.normal(size=(N, 2)) * noise
        x[:outliers] += 15.0
        xs.append(x)
        Rs.append(R)
        ts.append(t)
    return torch.tensor(P), torch.tensor(np.array(xs)), np.array(Rs), np.array(ts)


@pytest.mark.parametrize("N", [4, 9, 32])
@pytest.mark.parametrize("loss", cp.LOSSES)
@pytest.mark.parametrize("per_item_K", [False, True])
def test_gradcheck_x2d(N, loss, per_item_K):
    P, x, _, _ = scene(2, N, seed=N, outliers=0 if N == 4 else 1)
    K = torch.tensor(K_LM)
    if per_item_K:
        K = torch.stack([K, K * torch.tensor([[1.02, 1, 1], [1, 0.98, 1], [1, 1, 1]], dtype=torch.float64)])
    x.requires_grad_(True)
    R, t, info = cpt.pnp(x, P, K, loss=loss)
    assert info["status"] == ["success", "success"]
    assert torch.autograd.gradcheck(lambda a: cpt.pnp(a, P, K, loss=loss)[:2], (x,), **GC)


def test_gradcheck_x3d_K_cov_weights():
    P, x, _, _ = scene(2, 9, seed=3)
    rng = np.random.default_rng(4)
    A = rng.normal(size=(2, 9, 2, 2)) * 0.4
    cov = torch.tensor(A @ A.transpose(0, 1, 3, 2) + np.eye(2)).requires_grad_(True)
    w = torch.tensor(rng.uniform(0.5, 1.5, (2, 9))).requires_grad_(True)
    Pp = torch.stack([P, P * 1.01]).requires_grad_(True)   # per-item object points
    intr = torch.tensor([572.4, 573.6, 325.3, 242.0, 0.5], dtype=torch.float64, requires_grad=True)

    def K_of(p):
        z, o = torch.zeros((), dtype=torch.float64), torch.ones((), dtype=torch.float64)
        return torch.stack([torch.stack([p[0], p[4], p[2]]), torch.stack([z, p[1], p[3]]), torch.stack([z, z, o])])

    K = K_of(intr.detach())
    xd = x.detach()
    # x3d in metres: a step of 1e-4 would be 0.1 mm on a 20 cm object, too coarse; 1e-6 m is ~6e-4 px.
    assert torch.autograd.gradcheck(lambda a: cpt.pnp(xd, a, K, cov=cov.detach(), weights=w.detach())[:2], (Pp,),
                                    **dict(GC, eps=1e-6))
    assert torch.autograd.gradcheck(lambda a: cpt.pnp(xd, P, K_of(a), cov=cov.detach(), weights=w.detach())[:2], (intr,), **GC)
    assert torch.autograd.gradcheck(lambda a: cpt.pnp(xd, P, K, cov=a, weights=w.detach())[:2], (cov,), **GC)
    assert torch.autograd.gradcheck(lambda a: cpt.pnp(xd, P, K, cov=cov.detach(), weights=a)[:2], (w,), **GC)
    # All at once, with every other loss (the torch objective has one expression per loss).
    assert torch.autograd.gradcheck(
        lambda a, b, c: cpt.pnp(a, P, K, cov=b, weights=c, loss="quadratic")[:2], (x.requires_grad_(True), cov, w), **GC)
    assert torch.autograd.gradcheck(
        lambda a, b, c: cpt.pnp(a, P, K, cov=b, weights=c, loss="cauchy", cauchy_scale=1.5)[:2], (x, cov, w), **GC)


def test_every_loss_has_a_torch_objective():
    """The oracle's objective knows every core loss, at the core's default parameter."""
    s = torch.tensor([0.5, 4.0, 30.0], dtype=torch.float64)
    for loss in cp.LOSSES:
        key = cp.LOSS_PARAMETERS.get(loss)
        rho_s = rho(s, loss, None if key is None else cp.LOSS_PARAMETER_DEFAULTS[key])
        assert rho_s.shape == s.shape and torch.isfinite(rho_s).all(), loss
    assert cp.LOSS_PARAMETER_DEFAULTS == {"huber_delta": 1.345, "cauchy_scale": 2.0}
    c2 = 4.0
    assert torch.allclose(rho(s, "cauchy", 2.0), 0.5 * c2 * torch.log(1 + s / c2))
    with pytest.raises(ValueError, match="huber_delta: only with loss huber"):
        cpt.pnp(torch.zeros(1, 9, 2), np.zeros((9, 3)), np.eye(3), loss="quadratic", huber_delta=2.0)


def test_jacobian_matches_central_differences_of_the_solver():
    """info["J_pose_keypoints"] (the core's IFT J, tangent chart) against central differences of the forward pose."""
    P, x, _, _ = scene(1, 9, seed=11)
    K = torch.tensor(K_LM)
    R0, t0, info = cpt.pnp(x, P, K, pose_jacobian=True)
    J = info["J_pose_keypoints"][0].numpy()
    h = 1e-5
    Jn = np.zeros_like(J)
    for k in range(18):
        d = torch.zeros_like(x)
        d.view(-1)[k] = h
        Rp, tp, _ = cpt.pnp(x + d, P, K)
        Rm, tm, _ = cpt.pnp(x - d, P, K)
        # Left tangent: Exp(delta) = R R0^T; delta from the skew part (small angles).
        for sgn, R, t in ((1, Rp, tp), (-1, Rm, tm)):
            E = (R[0] @ R0[0].T).numpy()
            w = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]) / 2
            Jn[:3, k] += sgn * w / (2 * h)
            Jn[3:, k] += sgn * (t[0] - t0[0]).numpy() / (2 * h)
    assert_rel(J, Jn, rtol=1e-6, what="J vs central differences")


@pytest.mark.parametrize("loss", cp.LOSSES)
@pytest.mark.parametrize("per_item", [False, True])
def test_closed_form_gradients_equal_the_autograd_route(loss, per_item):
    """The core's closed-form backward of all five inputs against torch autograd through the same objective
    written in torch (tests/torch_oracle.py), with x3d and K shared (gradients summed over the items) or
    per item, and x2d's against J^T g with the core's J."""
    B, N = 3, 9
    P0, x, _, _ = scene(B, N, seed=5)
    rng = np.random.default_rng(6)
    K0 = K_LM.copy()
    K0[0, 1] = 0.8  # a skew, so that its gradient is exercised
    if per_item:
        P = (P0[None] + torch.tensor(rng.normal(size=(B, N, 3)) * 1e-3)).requires_grad_(True)
        K = torch.tensor(np.stack([K0 + np.diag([2.0 * i, -1.0 * i, 0.0]) for i in range(B)])).requires_grad_(True)
    else:
        P = P0.clone().requires_grad_(True)
        K = torch.tensor(K0).requires_grad_(True)
    A = rng.normal(size=(B, N, 2, 2)) * 0.4
    cov = torch.tensor(A @ A.transpose(0, 1, 3, 2) + np.eye(2)).requires_grad_(True)
    w = torch.tensor(rng.uniform(0.5, 1.5, (B, N))).requires_grad_(True)
    x.requires_grad_(True)
    R, t, info = cpt.pnp(x, P, K, cov=cov, weights=w, loss=loss, pose_jacobian=True)
    assert info["status"] == ["success"] * B
    gR, gt = torch.randn(B, 3, 3, dtype=torch.float64), torch.randn(B, 3, dtype=torch.float64)
    gx, gP, gK, gc, gw = torch.autograd.grad((R * gR).sum() + (t * gt).sum(), (x, P, K, cov, w))
    M = gR @ R.detach().transpose(1, 2)
    g_y = torch.cat([torch.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], -1), gt], -1)
    Jg = torch.bmm(info["J_pose_keypoints"].transpose(1, 2), g_y[:, :, None]).reshape(B, N, 2)
    assert_rel(gx.numpy(), Jg.numpy(), rtol=1e-10, what="x2d gradient vs J^T g")
    v = torch.linalg.solve(info["H_yy"], g_y[..., None])[..., 0]
    xx = x.detach().clone().requires_grad_(True)
    PP = P.detach().clone().requires_grad_(True)
    KK = K.detach().clone().requires_grad_(True)
    cc = (0.5 * (cov + cov.transpose(-1, -2))).detach().requires_grad_(True)
    ww = w.detach().clone().requires_grad_(True)
    y = torch.zeros(B, 6, dtype=torch.float64, requires_grad=True)
    key = cp.LOSS_PARAMETERS.get(loss)
    g = objective_gradient(y, R.detach(), t.detach(), xx, PP, KK, cc, ww, loss,
                           None if key is None else cp.LOSS_PARAMETER_DEFAULTS[key])
    oracle = torch.autograd.grad(-(g * v).sum(), (xx, PP, KK, cc, ww))
    for name, core, other in zip(("x2d", "x3d", "K", "cov", "weights"), (gx, gP, gK, gc, gw), oracle):
        assert core.shape == other.shape, name
        assert_rel(core.numpy(), other.numpy(), rtol=1e-8, what=f"{name} gradient, two routes")
    constant = np.zeros((3, 3), dtype=bool)  # K's entries that are not intrinsics get zero
    constant[1, 0] = True
    constant[2, :] = True
    assert (gK.numpy()[..., constant] == 0.0).all()


def test_pnp_batch_forms_J_only_when_asked_and_its_backward_names_bad_input():
    P, x, _, _ = scene(4, 9, seed=13)
    x2d, x3d = x.numpy(), P.numpy()
    cov = np.broadcast_to(np.array([[4.0, 0.5], [0.5, 2.0]]), (4, 9, 2, 2)).copy()
    lazy = cp.pnp_batch(x2d, x3d, K_LM, cov=cov)
    full = cp.pnp_batch(x2d, x3d, K_LM, cov=cov, pose_jacobian=True)
    assert "J_pose_keypoints" not in lazy and "J_tangent" not in lazy and lazy["H_yy"].shape == (4, 6, 6)
    for k in ("R", "t_m", "H_yy"):
        assert np.array_equal(lazy[k], full[k]), k
    g = np.random.default_rng(1).normal(size=(4, 6))
    args = (x2d, x3d, K_LM, lazy["R"], lazy["t_m"], lazy["H_yy"], g)
    out = cp.pnp_batch_backward(*args, cov=cov)
    assert sorted(out) == ["cov", "x2d"] and out["cov"].shape == (4, 9, 2, 2)
    assert_rel(out["x2d"], np.einsum("bkn,bk->bn", full["J_pose_keypoints"], g).reshape(4, 9, 2), rtol=1e-10,
               what="x2d gradient vs J^T g")
    assert np.array_equal(cp.pnp_batch_backward(*args, cov=cov, wrt=["x2d"], threads=1)["x2d"], out["x2d"])
    ok = np.array([True, False, True, True])
    H, R, t = lazy["H_yy"].copy(), lazy["R"].copy(), lazy["t_m"].copy()
    H[1], R[1], t[1] = np.nan, np.nan, np.nan       # a failed item's numbers: not read, ok is False
    masked = cp.pnp_batch_backward(x2d, x3d, K_LM, R, t, H, g, cov=cov, ok=ok)
    assert (masked["x2d"][1] == 0).all() and (masked["cov"][1] == 0).all()
    assert np.array_equal(masked["x2d"][[0, 2, 3]], out["x2d"][[0, 2, 3]])
    with pytest.raises(ValueError, match=r"H_yy\[1\]: not symmetric positive definite"):
        cp.pnp_batch_backward(x2d, x3d, K_LM, lazy["R"], lazy["t_m"], H, g, cov=cov)
    with pytest.raises(ValueError, match=r"R\[1\]: not a rotation"):
        cp.pnp_batch_backward(x2d, x3d, K_LM, R, t, lazy["H_yy"], g, cov=cov)
    bad_x = x2d.copy()
    bad_x[3, 7, 0] = np.inf
    with pytest.raises(ValueError, match=r"x2d\[3\]\[7\]: not finite"):
        cp.pnp_batch_backward(bad_x, *args[1:], cov=cov)
    with pytest.raises(ValueError, match="wrt: 'weights' needs weights"):
        cp.pnp_batch_backward(*args, wrt=["weights"])
    with pytest.raises(ValueError, match="wrt: 'R' is not one of x2d, cov, weights, x3d, K"):
        cp.pnp_batch_backward(*args, wrt=["R"])
    # The geometry: shaped as given, a shared one the sum of the per-item ones (in item order).
    geo = cp.pnp_batch_backward(*args, cov=cov, wrt=["x3d", "K"])
    assert sorted(geo) == ["K", "x3d"] and geo["x3d"].shape == (9, 3) and geo["K"].shape == (3, 3)
    each = cp.pnp_batch_backward(x2d, np.broadcast_to(x3d, (4, 9, 3)).copy(), np.broadcast_to(K_LM, (4, 3, 3)).copy(),
                                 *args[3:], cov=cov, wrt=["x3d", "K"], threads=2)
    assert each["x3d"].shape == (4, 9, 3) and each["K"].shape == (4, 3, 3)
    assert_rel(geo["x3d"], each["x3d"].sum(0), rtol=1e-12, what="shared x3d gradient vs the per-item sum")
    assert_rel(geo["K"], each["K"].sum(0), rtol=1e-12, what="shared K gradient vs the per-item sum")
    masked_geo = cp.pnp_batch_backward(x2d, x3d, K_LM, R, t, H, g, cov=cov, ok=ok, wrt=["x3d"])
    assert_rel(masked_geo["x3d"], each["x3d"][[0, 2, 3]].sum(0), rtol=1e-12, what="x3d gradient without item 1")
    with pytest.raises(ValueError, match="wrt: expected a sequence of names"):
        cp.pnp_batch_backward(*args, wrt="x2d")
    with pytest.raises(ValueError, match="wrt: 'x2d' is named twice"):
        cp.pnp_batch_backward(*args, wrt=["x2d", "x2d"])
    with pytest.raises(ValueError, match=r"ok: expected a bool array of shape \[B\] = \[4\]"):
        cp.pnp_batch_backward(*args, ok=np.ones(3, bool))
    with pytest.raises(ValueError, match=r"grad_pose: expected shape"):
        cp.pnp_batch_backward(*args[:6], g[:, :5])
    bad_R = lazy["R"].copy()
    bad_R[2, 0, 0] = 3.0
    with pytest.raises(ValueError, match=r"R\[2\]: not a rotation"):
        cp.pnp_batch_backward(x2d, x3d, K_LM, bad_R, lazy["t_m"], lazy["H_yy"], g)


def test_degenerate_items_get_zero_gradients_and_statuses():
    P, x, _, _ = scene(4, 9, seed=2)
    K = torch.tensor(K_LM)
    x = x.clone()
    x[1] = x[1, 0]                                  # all keypoints coincide: EPnP cannot solve
    Pb = P.expand(4, 9, 3).clone()
    x[2] = torch.tensor([320.0, 240.0]) + torch.randn(9, 2, dtype=torch.float64) * 1e-9  # image collapses
    x.requires_grad_(True)
    R, t, info = cpt.pnp(x, Pb, K, pose_jacobian=True)
    ok = info["ok"]
    assert ok[0] and ok[3] and not ok[1] and not ok[2], info["status"]
    for i in (1, 2):
        assert info["status"][i] != "success" and info["message"][i]
        assert torch.equal(R[i], torch.eye(3, dtype=R.dtype)) and torch.equal(t[i], torch.zeros(3, dtype=t.dtype))
        assert (info["J_pose_keypoints"][i] == 0).all() and (info["H_yy"][i] == 0).all()
    assert torch.isfinite(info["H_yy"]).all() and torch.isfinite(info["J_pose_keypoints"]).all()
    loss = (R ** 2).sum() + (t ** 2).sum()
    (g,) = torch.autograd.grad(loss, x, retain_graph=True)
    assert torch.isfinite(g).all()
    assert (g[1] == 0).all() and (g[2] == 0).all()
    assert (g[0] != 0).any() and (g[3] != 0).any()
    # A loss that turns the placeholder pose into NaN or inf (1 / t_z, t_z = 0): still exactly zero there.
    (g2,) = torch.autograd.grad((1.0 / t[:, 2]).sum(), x)
    assert torch.isfinite(g2).all() and (g2[1] == 0).all() and (g2[2] == 0).all() and (g2[0] != 0).any()


def test_point_behind_the_camera_fails_alone():
    P, x, _, _ = scene(3, 9, seed=6, outliers=0)
    K = torch.tensor(K_LM)
    Pb = P.expand(3, 9, 3).clone()
    Pb[1, 0, 2] -= 2.0                              # item 1: one object point 2 m behind the others
    x.requires_grad_(True)
    cov = torch.eye(2, dtype=torch.float64).expand(3, 9, 2, 2).clone().requires_grad_(True)
    Pb.requires_grad_(True)
    R, t, info = cpt.pnp(x, Pb, K, cov=cov)
    assert info["ok"].tolist() == [True, False, True]
    assert info["status"][1] == "initialization failed" and "behind" in info["message"][1]
    gx, gc, gP = torch.autograd.grad(R.sum() + t.sum(), (x, cov, Pb))
    for g in (gx, gc, gP):
        assert torch.isfinite(g).all()
        assert (g[1] == 0).all() and (g[0] != 0).any() and (g[2] != 0).any()


def test_dtype_device_and_bad_input():
    P, x, _, _ = scene(2, 9, seed=8)
    K = torch.tensor(K_LM)
    R, t, info = cpt.pnp(x.float(), P.float(), K.float())
    assert R.dtype == torch.float32 and t.dtype == torch.float32
    R64, t64, _ = cpt.pnp(x, P, K)
    assert torch.allclose(R.double(), R64, atol=1e-4)
    with pytest.raises(ValueError, match="x2d"):
        cpt.pnp(x[..., :1], P, K)
    with pytest.raises(ValueError, match="x3d"):
        cpt.pnp(x, P[:5], K)
    with pytest.raises(ValueError, match="x2d"):
        cpt.pnp(x[:, :3], P[:3], K)
    with pytest.raises(ValueError, match="K"):
        cpt.pnp(x, P, K * 2)
    bad = x.clone()
    bad[0, 3, 1] = float("nan")
    with pytest.raises(ValueError, match=r"x2d: NaN at index \[0, 3, 1\]"):
        cpt.pnp(bad, P, K)
    cov = torch.eye(2, dtype=torch.float64).expand(2, 9, 2, 2).clone()
    cov[1, 2] = -cov[1, 2]
    with pytest.raises(ValueError, match=r"covs\[1\]\[2\]"):
        cpt.pnp(x, P, K, cov=cov)
    with pytest.raises(ValueError, match=r"weights\[0\]\[4\]"):
        w = torch.ones(2, 9, dtype=torch.float64)
        w[0, 4] = 0.0
        cpt.pnp(x, P, K, weights=w)
    with pytest.raises(ValueError, match="loss"):
        cpt.pnp(x, P, K, loss="l1")


def test_shared_and_per_item_geometry_and_threads_agree():
    P, x, _, _ = scene(16, 9, seed=9)
    K = torch.tensor(K_LM)
    R1, t1, i1 = cpt.pnp(x, P, K, threads=1, pose_jacobian=True)
    R2, t2, i2 = cpt.pnp(x, P.expand(16, 9, 3), K.expand(16, 3, 3), threads=2, pose_jacobian=True)
    assert torch.equal(R1, R2) and torch.equal(t1, t2) and torch.equal(i1["J_pose_keypoints"], i2["J_pose_keypoints"])
    assert i1["jacobian"] is i1["J_pose_keypoints"]  # the deprecated key, for one release


def test_regions_match_the_estimator(duck):
    K, P, centers, radii = duck_arrays(duck)
    rng = np.random.default_rng(12)
    B = 4
    means = centers[None] + rng.normal(size=(B,) + centers.shape)
    covs = np.broadcast_to(np.diag([4.0, 9.0]), (B, len(P), 2, 2)).copy()
    est = cp.PoseEstimator(K, P)
    ref = est.estimate(means, covs, quantile=3.0, region="linearized", pose_jacobian=True)
    R, t, info = cpt.pnp(torch.tensor(means), torch.tensor(P), torch.tensor(K), cov=torch.tensor(covs), quantile=3.0,
                         region="linearized", pose_jacobian=True)
    assert_rel(R.numpy(), ref["R"], what="R")
    assert_rel(info["J_pose_keypoints"].numpy(), ref["J_pose_keypoints"], what="J")
    for k in ("rotation_shape", "rotation_volume_deg3", "translation_shape", "translation_volume_m3", "pose_covariance"):
        assert_rel(info["regions"][k].numpy(), ref[k], what=k)
    R, t, info = cpt.pnp(torch.tensor(means), torch.tensor(P), torch.tensor(K))
    assert info["regions"] is None and info["J_pose_keypoints"] is None and info["jacobian"] is None
    with pytest.raises(ValueError, match="no regions"):
        cpt.region_contains(R, t, info, ref["R"], ref["t_m"])


def tangent_error_deg(R_true, R_hat):
    """Log(R_true R_hat^T) in degrees (the tangent chart's error; angles below 90 degrees)."""
    E = R_true @ R_hat.T
    w = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]) / 2
    n = np.linalg.norm(w)
    return np.degrees(np.arcsin(n)) * w / n


@pytest.mark.parametrize("region", ["linearized", "joint"])
def test_region_contains_tests_the_true_pose(region):
    """Membership of the TRUE poses, by hand: block ellipsoids, or the 6-D ellipsoid for the joint rule."""
    P, x, Rs, ts = scene(40, 9, seed=21, noise=2.0, outliers=0)
    K = torch.tensor(K_LM)
    cov = torch.eye(2, dtype=torch.float64).expand(40, 9, 2, 2) * 4.0
    cal = {"joint_scale": 16.0, "joint_block_weights": [1.0, 1.0]} if region == "joint" else None
    R, t, info = cpt.pnp(x, P, K, cov=cov, quantile=0.5, region=region, pose_calibration=cal)
    assert info["ok"].all()
    inside = cpt.region_contains(R, t, info, Rs, ts)
    g = info["regions"]
    want_r, want_t, want_p = [], [], []
    for i in range(40):
        dr = tangent_error_deg(Rs[i], R[i].numpy())
        dt = ts[i] - t[i].numpy()
        sr = dr @ np.linalg.solve(g["rotation_shape"][i].numpy(), dr)
        st = dt @ np.linalg.solve(g["translation_shape"][i].numpy(), dt)
        want_r.append(sr <= float(g["rotation_scale"][i]))
        want_t.append(st <= float(g["translation_scale"][i]))
        if region == "joint":
            d = np.concatenate([dr, dt])
            want_p.append(d @ np.linalg.solve(g["joint_shape"][i].numpy(), d) <= float(g["joint_scale"][i]))
        else:
            want_p.append(want_r[-1] and want_t[-1])
    assert inside["rotation"].tolist() == want_r and inside["translation"].tolist() == want_t
    assert inside["pose"].tolist() == want_p
    assert 0 < sum(want_p) < 40, "a membership test needs poses on both sides"


def test_a_region_failure_keeps_the_pose_and_its_gradient():
    """Euler ZYX at pitch 90 (its singularity): the region is refused, the pose still trains."""
    rng = np.random.default_rng(3)
    P = rng.uniform(-0.1, 0.1, (9, 3))
    th = np.pi / 2
    R_true = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])  # pitch 90
    t_true = np.array([0.02, -0.01, 1.0])
    xs = []
    for b in range(2):
        Rb = R_true if b == 0 else rot(np.array([0.1, 0.2, 0.3]))
        xx = (K_LM @ (Rb @ P.T + t_true[:, None])).T
        xs.append(xx[:, :2] / xx[:, 2:])
    x = torch.tensor(np.array(xs)).requires_grad_(True)
    R, t, info = cpt.pnp(x, torch.tensor(P), torch.tensor(K_LM), quantile=3.0, rotation="euler-zyx")
    assert info["regions"]["region_status"][0] == "singular rotation chart", info["regions"]["region_status"]
    assert info["ok"].tolist() == [True, True] and info["status"] == ["success", "success"]
    assert np.abs(R[0].detach().numpy() - R_true).max() < 1e-8
    assert np.isnan(info["regions"]["rotation_volume_deg3"][0])
    (g,) = torch.autograd.grad(t.sum(), x)
    assert torch.isfinite(g).all() and (g[0] != 0).any()
