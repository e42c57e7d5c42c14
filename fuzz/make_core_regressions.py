#!/usr/bin/env python3
"""Writes the regression inputs of the core targets for the defects the fuzzers found (see the
Catch2 tests named "fuzz: ..." in tests/test_calibration.cpp). The inputs are encoded by hand in
the layout fuzz_common.hpp's Reader decodes: byte 0 picks the entry point, the rest is read by
FuzzedDataProvider from the END (so the values are listed in reading order and reversed)."""
import os, struct

ROOT = os.path.join(os.path.dirname(__file__), "..", "tests", "fuzz_corpus")
SPECIAL = {0.0: 0, 1.0: 2, float("nan"): 4, float("inf"): 5, 1e300: 12, 1e-300: 14, 1e150: 15, 1e-150: 16,
           1e20: 17, 0.5: 19}


class Enc:
    def __init__(self):
        self.seq = []  # bytes in reading order

    def byte(self, b):
        self.seq.append(b & 0xFF)

    def uint(self, value, nbytes):  # ConsumeIntegral: most significant byte read first
        for k in reversed(range(nbytes)):
            self.byte(value >> (8 * k))

    def integer(self, lo, hi, value):  # ConsumeIntegralInRange
        rng, nbytes = hi - lo, 0
        while nbytes < 8 and (rng >> (8 * nbytes)) > 0:
            nbytes += 1
        self.uint(value - lo, nbytes)

    def flag(self, v):
        self.byte(1 if v else 0)

    def special(self, v):
        self.byte(SPECIAL[v])

    def small_int(self, v):  # -128..127
        self.byte(40)
        self.byte(v + 128)

    def raw(self, v):
        self.byte(60)
        self.uint(struct.unpack("<Q", struct.pack("<d", v))[0], 8)

    def typical(self, u=0.0):  # typical + spread * u, u in [-1, 1]
        self.byte(200)
        self.uint(int(round((u + 1.0) * 32767.5)), 2)

    def data(self, op):
        return bytes([op]) + bytes(reversed(self.seq))


def gaussians(e, n_kp, cov_value, offset_value, s01=None):
    for _ in range(n_kp):
        e.typical(0.1), e.typical(-0.2)  # mean
        cov_value(e), cov_value(e)  # S00, S11
        if s01 is None:
            e.flag(True)  # S01 = 0
        else:
            e.flag(False), s01(e)
        offset_value(e), offset_value(e)  # x_gt - mean


def score_case(op, n_kp, cov_value, offset_value, q_writer, s01=None):
    e = Enc()
    e.integer(1, 5, n_kp), e.integer(1, 6, 1)  # N keypoints, L = 1 instance
    gaussians(e, n_kp, cov_value, offset_value, s01)
    e.typical(0.0)  # eps = 0.5
    e.flag(False)  # use a fuzzed quantile ...
    q_writer(e)  # ... this one
    e.flag(False)  # no radius cap
    return e.data(op)


ONE_MINUS_ULP = 1.0 - 2.0**-53

cases = {
    "fuzz_core_calibration": {
        # Euclidean ball of radius 1e300: r^2 I = inf, membership NaN (the centre was "outside").
        "ball_radius_square_overflows": score_case(5, 1, lambda e: e.typical(0.0), lambda e: e.typical(0.2),
                                                   lambda e: e.special(1e300)),
        # ... and of radius 1e-300: r^2 I = 0, a division by zero in the membership test.
        "ball_radius_square_underflows": score_case(5, 1, lambda e: e.typical(0.0), lambda e: e.typical(0.2),
                                                    lambda e: e.special(1e-300)),
        # Mahalanobis score of a keypoint 1e300 px away with a correlated covariance: inf - inf = NaN read as 0.
        "mahalanobis_far_keypoint_nan": score_case(4, 2, lambda e: e.typical(0.0), lambda e: e.special(1e300),
                                                   lambda e: e.typical(0.0), s01=lambda e: e.special(0.5)),
        # Paper-det score: covariance 1e200 I (det overflows, was accepted) and a keypoint 1e200 px off:
        # the score, 1.4, came out 0.
        "paper_det_cov_determinant_overflows": score_case(2, 1, lambda e: e.raw(1e200), lambda e: e.raw(1e200),
                                                          lambda e: e.typical(0.0)),
        # Mahalanobis, covariance [a a; a 1] with a = 1 - 2^-53: det 1.1e-16 > 0 was accepted, but the
        # Cholesky pivot rounds to 0, so the region's equal-area radius was 0 and its centre "outside".
        "mahalanobis_cov_cholesky_pivot_zero": score_case(4, 1, lambda e, v=iter([ONE_MINUS_ULP, 1.0]): e.raw(next(v)),
                                                          lambda e: e.typical(0.0),
                                                          lambda e: e.typical(0.0), s01=lambda e: e.raw(ONE_MINUS_ULP)),
        # conformal_rank with n > 2^53 returned a rank above n + 1.
        "rank_n_above_2pow53": None,
    },
}
e = Enc()
e.flag(False), e.uint(15333583363383131652, 8)  # n from the full uint64 range
e.special(1e-150)  # eps
e.flag(True)  # exact rule
cases["fuzz_core_calibration"]["rank_n_above_2pow53"] = e.data(0)

for target, files in cases.items():
    os.makedirs(os.path.join(ROOT, target), exist_ok=True)
    for name, data in files.items():
        with open(os.path.join(ROOT, target, "regression_" + name), "wb") as f:
            f.write(data)
print("wrote", sum(len(v) for v in cases.values()), "regression inputs")
