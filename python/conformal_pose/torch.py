"""conformal_pose.torch: a batched, differentiable PnP layer with exact IFT gradients and calibrated regions.

    R, t, info = conformal_pose.torch.pnp(x2d, x3d, K, cov=None, weights=None, loss="huber", huber_delta=None)

Forward: the C++ batch estimator (``conformal_pose.pnp_batch``: EPnP, Levenberg-Marquardt, exact IFT) on
every item, on ``threads`` threads with the GIL released. Item i minimises

    O(y) = sum_n rho(r_n^T W_n r_n),   r_n = pi(K_i, R x3d_in + t) - x2d_in,   W_n = weights_in * cov_in^-1

(cov = identity in px^2 and weights = 1 when not given; rho one of ``conformal_pose.LOSSES``: Huber with
threshold ``huber_delta`` on the Mahalanobis distance, quadratic, or Cauchy with scale ``cauchy_scale``;
a parameter left None takes the core's default, ``conformal_pose.LOSS_PARAMETER_DEFAULTS``).

Backward (the implicit function theorem at the returned pose, y = (delta, t), R = Exp(delta) R_hat):
with v = H_yy^-1 g, H_yy the core's exact Hessian (full Hessian of the same robust objective at the
returned pose, no Gauss-Newton approximation), each input's gradient is -d/dtheta (grad_y O . v):
all five inputs in closed form by the C++ core (``conformal_pose.pnp_batch_backward``), in one pass over
the correspondences per item; J = dy/dx2d is never formed (x2d's gradient is J^T g). A shared x3d or K
gets the sum of its items' gradients. Exact (no finite differences, no torch graph of the objective);
computed only for the inputs that require grad.
``cov`` is symmetrised, (cov + cov^T)/2, before use, so its gradient is symmetric. K's gradient is in
its five intrinsics (fx, skew, cx, fy, cy); its constant entries (the zeros and the 1) get zero.

Failure policy: an item whose EPnP, LM or IFT fails (coincident keypoints, a point behind the camera, a
singular Hessian) never raises and never puts a NaN into the batch's gradients: its R is the identity,
its t zero, its J and H_yy zero, its gradient exactly zero (whatever the upstream gradient of its
placeholder pose, NaN included), ``info["ok"][i]`` is False and ``info["status"][i]`` names the stage.
Mask your loss with ``torch.where(info["ok"], loss_i, 0)`` (a product with ok would keep a NaN that
your loss makes of the placeholder). A region that cannot be formed (status "region failed") does not
fail the pose: the item keeps its pose and gradient, and ``info["regions"]["region_status"]`` says why
its region numbers are NaN. Bad input (wrong shapes, NaN, a covariance that is not SPD, a weight
<= 0, N < 4) raises ValueError naming the argument.

Dtypes and devices: computed in float64; R and t come back in x2d's dtype and on x2d's device. Only the
CPU computes: a CUDA tensor is copied to the host and the results back (one copy each way).

Regions from the same call: pass ``quantile`` (a float or the result of calibrate_keypoints) and, for
the calibrated rules, ``region`` and ``pose_calibration`` (PoseEstimator.calibrate_pose or the CLI's
calibrate-pose dict); ``info["regions"]`` then holds the rotation and translation regions (and for
region="joint" the 6-D region) as float64 tensors, keys as in docs/design.md 8. Regions are not
differentiated. Rotation regions are in the chart ``rotation`` (default "tangent", degrees).
"""
from typing import Any, Dict, List, Optional, Tuple, TypedDict, Union, cast

import numpy as _np
import torch as _torch
from numpy.typing import ArrayLike

from . import _core
from ._types import PoseResult

__all__ = ["pnp", "region_contains", "PnpInfo"]


class PnpInfo(TypedDict):
    """pnp's third result (tensors float64 unless said; B items, N keypoints)."""
    ok: _torch.Tensor                # [B] bool
    status: List[str]                # "success" or the failing stage
    message: List[str]
    gradient_norm: _torch.Tensor     # [B]
    J_pose_keypoints: Optional[_torch.Tensor]  # [B,6,2N] with pose_jacobian=True: tangent delta (rad) then t (m)
    jacobian: Optional[_torch.Tensor]          # deprecated key of J_pose_keypoints (one release)
    H_yy: _torch.Tensor              # [B,6,6]
    regions: Optional[Dict[str, Any]]  # None without quantile; else tensors under the estimate()'s region keys


_TensorLike = Union[_torch.Tensor, ArrayLike]

_REGION_KEYS = ("pose_covariance", "rotation_center", "rotation_shape", "rotation_scale", "rotation_volume_deg3",
                "translation_center", "translation_shape", "translation_scale", "translation_volume_m3",
                "joint_center", "joint_shape", "joint_scale", "joint_volume_deg3_m3")


def _numpy64(x):
    """A detached, CPU, C-contiguous float64 numpy view or copy of a tensor (None stays None)."""
    if x is None:
        return None
    return _np.ascontiguousarray(x.detach().to("cpu", _torch.float64).numpy())


def _symmetrised(cov):
    """(cov + cov^T) / 2 for cov[..., 2, 2], a new array. Its gradient is the symmetric part of the
    gradient with respect to the result, and the core's cov gradient is symmetric already, so the
    Function takes the raw cov and returns that gradient as it is (no autograd node of its own:
    torch's strided (cov + cov^T) / 2 and its backward were slow next to a dense solve)."""
    out = cov.copy()
    off = 0.5 * (cov[..., 0, 1] + cov[..., 1, 0])
    out[..., 0, 1] = off
    out[..., 1, 0] = off
    return out


def _repair_region_failures(res, x2d, x3d, K, cov, weights, config):
    """Items whose pose solved but whose region did not (status "region failed": a singular chart or
    a degenerate covariance) get their pose, J and H_yy back by a pose-only solve of those items, so
    that asking for regions never changes which items train. Their regions stay NaN and their
    region_status says why."""
    failed = _np.flatnonzero(res["status"] == "region failed")
    if failed.size == 0:
        return
    pick = lambda a, per_item: None if a is None else (_numpy64(a)[failed] if per_item else _numpy64(a))
    again = _core.pnp_batch(pick(x2d, True), pick(x3d, x3d.dim() == 3), pick(K, K.dim() == 3), cov=pick(cov, True),
                            weights=pick(weights, True), loss=config["loss"], **config["loss_parameters"],
                            rotation=config["rotation"], threads=config["threads"],
                            pose_jacobian=config["pose_jacobian"])
    for key in ("R", "t_m", "J_pose_keypoints", "H_yy", "gradient_norm"):
        if key in res:
            res[key][failed] = again[key]
    res["ok"][failed] = again["ok"]
    res["status"][failed] = again["status"]
    for j, i in enumerate(failed):
        res["message"][i] = again["message"][j] or res["message"][i]


class _PnPFunction(_torch.autograd.Function):
    @staticmethod
    def forward(ctx, x2d, x3d, K, cov, weights, config):
        arrays = tuple(_numpy64(x) for x in (x2d, x3d, K, cov, weights))
        if cov is not None:
            arrays = arrays[:3] + (_symmetrised(arrays[3]),) + arrays[4:]
        res = _core.pnp_batch(arrays[0], arrays[1], arrays[2], cov=arrays[3], weights=arrays[4], loss=config["loss"],
                              **config["loss_parameters"], quantile=config["quantile"], score=config["score"],
                              region=config["region"], pose_calibration=config["pose_calibration"],
                              rotation=config["rotation"], threads=config["threads"],
                              pose_jacobian=config["pose_jacobian"])
        _repair_region_failures(res, x2d, x3d, K, cov, weights, config)
        config["result"] = res
        ok = _torch.from_numpy(res["ok"].copy())
        bad = ~ok
        # Failed items (NaN from the core): a finite placeholder pose, zero J and H_yy in the result
        # (these arrays are what info returns), and nothing that could carry a NaN into backward.
        R = _torch.from_numpy(res["R"])
        t = _torch.from_numpy(res["t_m"])
        R[bad] = _torch.eye(3, dtype=R.dtype)
        t[bad] = 0.0
        if "J_pose_keypoints" in res:
            _torch.from_numpy(res["J_pose_keypoints"])[bad] = 0.0
        _torch.from_numpy(res["H_yy"])[bad] = 0.0
        H = _torch.from_numpy(res["H_yy"]).clone()  # info's H_yy is the caller's to change
        # The float64 arrays the core read, for the backward's pass (no second conversion).
        ctx.arrays = arrays
        ctx.config = {k: config[k] for k in ("loss", "loss_parameters", "threads")}
        ctx.save_for_backward(x2d, x3d, K, cov, weights, R, t, H, ok)
        ctx.mark_non_differentiable(ok)
        out_dtype = x2d.dtype if x2d.is_floating_point() else _torch.float64
        return R.to(x2d.device, out_dtype), t.to(x2d.device, out_dtype), ok.to(x2d.device)

    @staticmethod
    def backward(ctx, gR, gt, _gok):
        x2d, x3d, K, cov, weights, R, t, H, ok = ctx.saved_tensors
        B = x2d.shape[0]
        f64 = _torch.float64
        gR = _torch.zeros(B, 3, 3, dtype=f64) if gR is None else gR.detach().to("cpu", f64)
        gt = _torch.zeros(B, 3, dtype=f64) if gt is None else gt.detach().to("cpu", f64)
        # dL/d delta for R = Exp(delta) R_hat: dR/d delta_k = [e_k]x R_hat, so g_k = <gR R_hat^T, [e_k]x>.
        M = gR @ R.transpose(1, 2)
        g_delta = _torch.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], -1)
        # where, not a product: an upstream NaN of a failed item (a loss of its placeholder pose)
        # must not survive as NaN * 0.
        g_y = _torch.where(ok[:, None], _torch.cat([g_delta, gt], -1), _torch.zeros((), dtype=f64))  # [B,6]
        grads = [None] * 6
        # Every input by the core's closed-form pass (no J), zero for a failed item.
        names = ("x2d", "x3d", "K", "cov", "weights")
        wanted = [i for i in range(5) if ctx.needs_input_grad[i]]
        if wanted:
            a = ctx.arrays
            out = _core.pnp_batch_backward(a[0], a[1], a[2], R.numpy(), t.numpy(), H.numpy(), g_y.numpy(), cov=a[3],
                                           weights=a[4], ok=ok.numpy(), loss=ctx.config["loss"],
                                           **ctx.config["loss_parameters"], wrt=[names[i] for i in wanted],
                                           threads=ctx.config["threads"])
            for i in wanted:
                x = (x2d, x3d, K, cov, weights)[i]
                grads[i] = _torch.from_numpy(out[names[i]]).to(x.device, x.dtype)
        return tuple(grads)


def _as_tensor(x: Optional[_TensorLike], name: str) -> Optional[_torch.Tensor]:
    if x is None:
        return None
    if isinstance(x, _torch.Tensor):
        return x
    try:
        return _torch.as_tensor(_np.asarray(x, dtype=_np.float64))
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected a tensor or an array of numbers ({e})") from None


def _required_tensor(x: _TensorLike, name: str) -> _torch.Tensor:
    t = _as_tensor(x, name)
    if t is None:
        raise ValueError(f"{name}: expected a tensor, got None")
    return t


def pnp(x2d: _TensorLike, x3d: _TensorLike, K: _TensorLike, cov: Optional[_TensorLike] = None,
        weights: Optional[_TensorLike] = None, loss: str = "huber", huber_delta: Optional[float] = None,
        cauchy_scale: Optional[float] = None, quantile: Union[float, _core.ConformalQuantile, None] = None,
        region: str = "unit", pose_calibration: Union[_core.PoseScaleCalibration, Dict[str, Any], None] = None,
        score: Optional[str] = None, rotation: str = "tangent", threads: int = 0,
        pose_jacobian: bool = False) -> Tuple[_torch.Tensor, _torch.Tensor, PnpInfo]:
    """Differentiable batched PnP. See the module docstring.

    x2d[B,N,2] (px), x3d[N,3] or [B,N,3] (m), K[3,3] or [B,3,3], cov None|[B,N,2,2] (px^2),
    weights None|[B,N] (> 0). Returns (R[B,3,3], t[B,3], info) with info = {"ok"[B] (bool tensor),
    "status" (list of str: "success" or the failing stage), "message" (list of str),
    "gradient_norm"[B], "J_pose_keypoints"[B,6,2N] with pose_jacobian=True, else None (dy/dx2d, rows:
    tangent delta in rad then t in m; columns u1,v1,u2,v2,..; also under its deprecated key "jacobian"
    for one release), "H_yy"[B,6,6] (both zero for a failed item), "regions" (dict of tensors, or None
    without quantile; NaN for a failed item, whose ok is False)}.
    Differentiable in x2d, x3d, K, cov and weights.
    """
    x2d_t = _required_tensor(x2d, "x2d")
    x3d_t = _required_tensor(x3d, "x3d")
    K_t = _required_tensor(K, "K")
    cov_t = _as_tensor(cov, "cov")
    weights_t = _as_tensor(weights, "weights")
    if x2d_t.dim() != 3 or x2d_t.shape[-1] != 2:
        raise ValueError(f"x2d: expected shape [B, N, 2], got {tuple(x2d_t.shape)}")
    if cov_t is not None and (cov_t.dim() != 4 or tuple(cov_t.shape[-2:]) != (2, 2)):
        raise ValueError(f"cov: expected shape [B, N, 2, 2], got {tuple(cov_t.shape)}")
    given = {"huber_delta": huber_delta, "cauchy_scale": cauchy_scale}
    parameters: Dict[str, Optional[float]] = {k: None if v is None else float(v) for k, v in given.items()}
    config: Dict[str, Any] = {"loss": loss, "loss_parameters": parameters, "quantile": quantile,
                              "score": score, "region": region, "pose_calibration": pose_calibration,
                              "rotation": rotation, "threads": int(threads), "pose_jacobian": bool(pose_jacobian)}
    R, t, ok = _PnPFunction.apply(x2d_t, x3d_t, K_t, cov_t, weights_t, config)
    res: Dict[str, Any] = config["result"]
    J = _torch.from_numpy(res["J_pose_keypoints"]) if pose_jacobian else None
    regions: Optional[Dict[str, Any]] = None
    if quantile is not None:
        regions = {k: _torch.from_numpy(res[k]) for k in _REGION_KEYS if k in res}
        regions["region_status"] = [str(s) for s in res["region_status"]]
        regions["rotation"] = rotation
        regions["region"] = region
    info: PnpInfo = {
        "ok": ok,
        "status": [str(s) for s in res["status"]],
        "message": list(res["message"]),
        "gradient_norm": _torch.from_numpy(res["gradient_norm"]),
        "J_pose_keypoints": J,
        "jacobian": J,  # deprecated key (one release, CHANGELOG.md)
        "H_yy": _torch.from_numpy(res["H_yy"]),
        "regions": regions,
    }
    return R, t, info


def region_contains(R: _torch.Tensor, t: _torch.Tensor, info: PnpInfo, R_gt: _TensorLike,
                    t_gt: _TensorLike) -> Dict[str, _torch.Tensor]:
    """Whether true poses lie in the regions of a pnp(..., quantile=...) call: dict of bool tensors
    rotation[B], translation[B], pose[B] (pose: the 6-D region for region="joint", both blocks otherwise;
    False for a failed item)."""
    regions = info.get("regions")
    if regions is None:
        raise ValueError("info: no regions (call pnp with quantile=...)")
    result: Dict[str, Any] = {k: (v.numpy() if isinstance(v, _torch.Tensor) else v) for k, v in regions.items()}
    result["R"] = _numpy64(R)
    result["t_m"] = _numpy64(t)
    result["ok"] = info["ok"].cpu().numpy()
    out = _core.pose_region_contains(cast(PoseResult, result), _np.asarray(_numpy64(_required_tensor(R_gt, "R_gt"))),
                                     _np.asarray(_numpy64(_required_tensor(t_gt, "t_gt"))))
    return {k: _torch.from_numpy(v) for k, v in out.items()}
