"""A test oracle for conformal_pose.torch's backward: the core's objective written in torch, so that
autograd through it gives the mixed derivatives the core computes in closed form
(ift/ift_adjoint.hpp). Not used by the package."""
import torch


def skew(v):
    """[v]x for v[..., 3]."""
    z = torch.zeros_like(v[..., 0])
    return torch.stack([
        torch.stack([z, -v[..., 2], v[..., 1]], -1),
        torch.stack([v[..., 2], z, -v[..., 0]], -1),
        torch.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def rho(s, loss, parameter):
    """The core's losses (objective/losses.hpp) on the squared whitened residual s, in torch: one
    branch per name of conformal_pose.LOSSES (a test checks that none is missing)."""
    if loss == "huber":
        d2 = parameter * parameter
        # The linear branch's sqrt is taken on s clamped into it, so the unused branch stays finite.
        return torch.where(s <= d2, 0.5 * s, parameter * (torch.sqrt(torch.clamp(s, min=d2)) - 0.5 * parameter))
    if loss == "quadratic":
        return 0.5 * s
    if loss == "cauchy":
        c2 = parameter * parameter
        return 0.5 * c2 * torch.log1p(s / c2)
    raise ValueError(f"loss: '{loss}' has no torch expression in the oracle")


def objective_gradient(y, R_hat, t_hat, x2d, x3d, K, cov, weights, loss, parameter):
    """grad_y O at y = 0, per item [B, 6], as a differentiable function of (x2d, x3d, K, cov, weights).

    The same objective as the C++ core (objective/pinhole_objective.hpp): R = (I + [delta]x) R_hat to first
    order (all the mixed derivative needs), pinhole with skew, W = weights * cov^-1."""
    B, N = x2d.shape[0], x2d.shape[1]
    R = (torch.eye(3, dtype=y.dtype) + skew(y[:, :3])) @ R_hat                      # [B,3,3]
    t = t_hat + y[:, 3:]
    X = x3d if x3d.dim() == 3 else x3d.unsqueeze(0).expand(B, N, 3)
    Kb = K if K.dim() == 3 else K.unsqueeze(0).expand(B, 3, 3)
    p = torch.einsum("bij,bnj->bni", R, X) + t[:, None, :]                            # [B,N,3]
    Z = p[..., 2]
    u = (Kb[:, 0, 0, None] * p[..., 0] + Kb[:, 0, 1, None] * p[..., 1]) / Z + Kb[:, 0, 2, None]
    v = Kb[:, 1, 1, None] * p[..., 1] / Z + Kb[:, 1, 2, None]
    r = torch.stack([u, v], -1) - x2d                                                  # [B,N,2]
    if cov is None:
        s = (r * r).sum(-1)
    else:
        a, b, c, d = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 0], cov[..., 1, 1]
        det = a * d - b * c
        s = (d * r[..., 0] ** 2 - (b + c) * r[..., 0] * r[..., 1] + a * r[..., 1] ** 2) / det
    if weights is not None:
        s = s * weights
    O = rho(s, loss, parameter).sum()
    (g,) = torch.autograd.grad(O, y, create_graph=True)
    return g
