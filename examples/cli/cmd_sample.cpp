// conformal-pose sample: the RANSAG baseline (Yang & Pavone 2023) on keypoint balls, with the convex
// hulls of its samples in Euler ZYX (deg^3) and translation (m^3), as the paper measured them.
#include <chrono>
#include <iostream>
#include <string>

#include "cli_pose.hpp"

#ifdef CONFORMAL_POSE_HAVE_BASELINES
#include "conformal_pose/baselines/ransag.hpp"
#endif

namespace cp_cli {

namespace {
constexpr long kMaxTrials = 10000000;  // 1e7: about 10 s; beyond that a typo is likelier than intent
}  // namespace

int run_sample(int argc, char** argv) {
  const Args args(argc, argv, 1, {"trials", "seed"});
  const long trials = args.integer("trials", 5000);
  if (trials < 1 || trials > kMaxTrials)
    throw CliError("--trials: must be a positive integer <= 10000000, got " + args.get("trials", ""));
  const long seed = args.integer("seed", 0);
  if (seed < 0) throw CliError("--seed: must be a non-negative integer, got " + args.get("seed", ""));

  const json in = parse_json(read_stdin(), "stdin");
  const auto cam = camera(in);
  const auto points = object_points(in);
  const auto regions = balls(field(in, "keypoint_balls", ""), "keypoint_balls");
  if (regions.size() != points.size())
    throw CliError("keypoint_balls: " + std::to_string(regions.size()) + " balls but keypoints_3d_m has " +
                   std::to_string(points.size()));

#ifdef CONFORMAL_POSE_HAVE_BASELINES
  conformal_pose::RansagOptions opt;
  opt.trials = static_cast<std::size_t>(trials);
  opt.seed = static_cast<std::uint64_t>(seed);
  opt.keep_samples = true;
  const auto t0 = std::chrono::steady_clock::now();
  const conformal_pose::RansagResult r = conformal_pose::ransag(cam, points, regions, opt);
  const conformal_pose::RansagRegion region = conformal_pose::ransag_region(r);
  const auto t1 = std::chrono::steady_clock::now();

  ojson out;
  out["trials"] = r.trials;
  out["valid"] = r.valid;
  if (r.ok()) {
    ojson pose;
    pose["R"] = to_json(r.average.R);
    pose["t_m"] = to_json(r.average.t);
    if (!conformal_pose::detail::all_finite(r.average.R) || !conformal_pose::detail::all_finite(r.average.t))
      throw CliError("average_pose: result is not finite");
    out["average_pose"] = pose;
  } else {
    out["average_pose"] = nullptr;
  }
  const auto vr = region.rotation_volume_deg3();
  const auto vt = region.translation_volume_m3();
  out["rotation_hull_volume_deg3"] = vr ? ojson(finite_out(*vr, "rotation_hull_volume_deg3")) : ojson(nullptr);
  out["translation_hull_volume_m3"] = vt ? ojson(finite_out(*vt, "translation_hull_volume_m3")) : ojson(nullptr);
  out["microseconds"] = std::chrono::duration<double, std::micro>(t1 - t0).count();
  std::cout << out.dump(2) << std::endl;
  return 0;
#else
  (void)cam;
  throw CliError("sample: this build has no qhull (conformal_pose::baselines); rebuild with libqhull-dev");
#endif
}

}  // namespace cp_cli
