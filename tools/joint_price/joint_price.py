#!/usr/bin/env python3
"""The price of the joint guarantee (issue 14), per split: block volumes of the joint rules over those of
per-block pose-conformal, from the records of dump_records.cpp, next to three references.

For every (seed, split): pose-conformal c_R, c_t on all calibration records; Joint with block weights
(median / chi^2_3 median) on the first half and its quantile on the rest; JointProduct likewise (the
library's rules, re-implemented here on the same records). Every instance has the same shape in both
rules, so a block's volume ratio is (c w_b / c_b)^1.5 exactly. Printed per split, averaged over seeds:
  - measured: the rules above (what `conformal-pose evaluate` reports as V ratios);
  - gauss_n: the same rules on exactly Gaussian errors with the same n (finite-sample Gaussian theory);
  - oracle: the rules with every record of every seed pooled (n ~ 28000): the price of an ellipsoid of
    this shape for the replica's own error distribution, without finite-sample noise;
  - variants tried: weights from 1/4 of the calibration set, weights from the block 90 % quantile,
    weights minimising the 6-D volume on the held-out half, a full 6x6 shape correction fitted there.
Also the whole-pose coverage of each rule on the test records.

  python3 tools/joint_price/joint_price.py RECORDS.bin [--eps 0.1] [--gauss-reps 4000]
"""
import argparse

import numpy as np

CHI3_MEDIAN = 2.365973884375338
CHI3_Q90 = 6.251388631170325


def cq(s, eps):
    """The exact conformal quantile: the ceil((m+1)(1-eps))-th smallest of m scores (inf if beyond)."""
    m = len(s)
    k = int(np.ceil((m + 1) * (1 - eps)))
    return np.sort(s)[k - 1] if k <= m else np.inf


def maha(S, d):
    return np.einsum("ni,ni->n", d, np.linalg.solve(S, d[..., None])[..., 0])


def rules(sR, st, s6_of, eps, h):
    """(joint R, joint t, product R, product t) volume ratios; s6_of(D) = 6-D scores of the second part."""
    cR, ct = cq(sR, eps), cq(st, eps)
    wR, wt = np.median(sR[:h]) / CHI3_MEDIAN, np.median(st[:h]) / CHI3_MEDIAN
    c = cq(s6_of(wR, wt), eps)
    cu = cq(np.maximum(sR[h:] / wR, st[h:] / wt), eps)
    return np.array([(c * wR / cR) ** 1.5, (c * wt / ct) ** 1.5, (cu * wR / cR) ** 1.5, (cu * wt / ct) ** 1.5]), (wR, wt, c, cu)


def block_d(wR, wt):
    return np.r_[np.full(3, 1 / np.sqrt(wR)), np.full(3, 1 / np.sqrt(wt))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records")
    ap.add_argument("--eps", type=float, default=0.1)
    ap.add_argument("--gauss-reps", type=int, default=4000)
    a = ap.parse_args()
    eps = a.eps
    x = np.fromfile(a.records).reshape(-1, 46)
    splits = np.unique(x[:, 1]).astype(int)
    seeds = np.unique(x[:, 0])
    rng = np.random.default_rng(0)
    print(f"{len(seeds)} seeds, {len(splits)} splits; ratios are block volume over pose-conformal's, mean over seeds")
    print("| split | n cal | measured joint R / t | product R / t | gauss_n joint / product | oracle joint R / t | "
          "oracle product R / t | coverage joint / product / pose-conformal (both blocks) | "
          "variants joint R / t: 1/4 held out; q90 weights; volume-optimal weights; 6x6 shape |")
    print("|---|---:|---|---|---|---|---|---|---|")
    for k in splits:
        meas, cov, var = [], [], []
        pooled = []
        n_cal = None
        for seed in seeds:
            sel = (x[:, 0] == seed) & (x[:, 1] == k)
            cal = x[sel & (x[:, 2] == 0)]
            te = x[sel & (x[:, 2] == 1)]
            cal, te = cal[cal[:, 3] == 1], te[te[:, 3] == 1]
            pooled.append(np.vstack([cal, te]))
            dc, Sc = cal[:, 4:10], cal[:, 10:].reshape(-1, 6, 6)
            dt, St = te[:, 4:10], te[:, 10:].reshape(-1, 6, 6)
            n = len(dc)
            n_cal = n
            h = n // 2
            sR, st = maha(Sc[:, :3, :3], dc[:, :3]), maha(Sc[:, 3:, 3:], dc[:, 3:])
            r, (wR, wt, c, cu) = rules(sR, st, lambda wR, wt: maha(Sc[h:], dc[h:] * block_d(wR, wt)), eps, h)
            meas.append(r)
            tR, tt = maha(St[:, :3, :3], dt[:, :3]), maha(St[:, 3:, 3:], dt[:, 3:])
            cR, ct = cq(sR, eps), cq(st, eps)
            cov.append([(maha(St, dt * block_d(wR, wt)) <= c).mean(), ((tR <= cu * wR) & (tt <= cu * wt)).mean(),
                        ((tR <= cR) & (tt <= ct)).mean()])
            v = []
            h4 = n // 4
            w4 = (np.median(sR[:h4]) / CHI3_MEDIAN, np.median(st[:h4]) / CHI3_MEDIAN)
            c4 = cq(maha(Sc[h4:], dc[h4:] * block_d(*w4)), eps)
            v += [(c4 * w4[0] / cR) ** 1.5, (c4 * w4[1] / ct) ** 1.5]
            wq = (cq(sR[:h], eps) / CHI3_Q90, cq(st[:h], eps) / CHI3_Q90)
            cqw = cq(maha(Sc[h:], dc[h:] * block_d(*wq)), eps)
            v += [(cqw * wq[0] / cR) ** 1.5, (cqw * wq[1] / ct) ** 1.5]
            grid = np.exp(np.linspace(-2.5, 2.5, 101))
            base = wR / wt
            obj = [3 * np.log(cq(sR[:h] / (base * g) + st[:h], eps)) + 1.5 * np.log(g) for g in grid]
            rho = base * grid[int(np.argmin(obj))]
            co = cq(maha(Sc[h:], dc[h:] * block_d(rho, 1.0)), eps)
            v += [(co * rho / cR) ** 1.5, (co / ct) ** 1.5]
            L = np.linalg.cholesky(Sc)
            z = np.linalg.solve(L, dc[..., None])[..., 0]
            C = z[:h].T @ z[:h] / h
            cs = cq(np.einsum("ni,ni->n", z[h:], np.linalg.solve(C, z[h:].T).T), eps)
            Lt = np.linalg.cholesky(St)
            Sh = Lt @ C @ Lt.transpose(0, 2, 1)
            v += [(cs ** 1.5 * np.sqrt(np.linalg.det(Sh[:, :3, :3]))).mean() / (cR ** 1.5 * np.sqrt(np.linalg.det(St[:, :3, :3]))).mean(),
                  (cs ** 1.5 * np.sqrt(np.linalg.det(Sh[:, 3:, 3:]))).mean() / (ct ** 1.5 * np.sqrt(np.linalg.det(St[:, 3:, 3:]))).mean()]
            var.append(v)
        meas, cov, var = np.mean(meas, 0), np.mean(cov, 0), np.mean(var, 0)
        # Finite-sample Gaussian theory at this n.
        g = []
        for _ in range(a.gauss_reps):
            e = rng.normal(size=(n_cal, 6))
            gR, gt = (e[:, :3] ** 2).sum(1), (e[:, 3:] ** 2).sum(1)
            hh = n_cal // 2
            r, _ = rules(gR, gt, lambda wR, wt: gR[hh:] / wR + gt[hh:] / wt, eps, hh)
            g.append(r)
        g = np.mean(g, 0)
        # Oracle: all records of this split pooled, asymptotic quantiles.
        P = np.vstack(pooled)
        d, S = P[:, 4:10], P[:, 10:].reshape(-1, 6, 6)
        sR, st = maha(S[:, :3, :3], d[:, :3]), maha(S[:, 3:, 3:], d[:, 3:])
        wR, wt = np.median(sR) / CHI3_MEDIAN, np.median(st) / CHI3_MEDIAN
        c = np.quantile(maha(S, d * block_d(wR, wt)), 1 - eps)
        cu = np.quantile(np.maximum(sR / wR, st / wt), 1 - eps)
        qR, qt = np.quantile(sR, 1 - eps), np.quantile(st, 1 - eps)
        o = [(c * wR / qR) ** 1.5, (c * wt / qt) ** 1.5, (cu * wR / qR) ** 1.5, (cu * wt / qt) ** 1.5]
        print(f"| {k} | {n_cal} | {meas[0]:.2f} / {meas[1]:.2f} | {meas[2]:.2f} / {meas[3]:.2f} | "
              f"{(g[0] + g[1]) / 2:.2f} / {(g[2] + g[3]) / 2:.2f} | {o[0]:.2f} / {o[1]:.2f} | {o[2]:.2f} / {o[3]:.2f} | "
              f"{cov[0]:.3f} / {cov[1]:.3f} / {cov[2]:.3f} | "
              f"{var[0]:.2f} / {var[1]:.2f}; {var[2]:.2f} / {var[3]:.2f}; {var[4]:.2f} / {var[5]:.2f}; {var[6]:.2f} / {var[7]:.2f} |")


if __name__ == "__main__":
    main()
