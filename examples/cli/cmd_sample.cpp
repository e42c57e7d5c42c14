// conformal-pose sample: the RANSAG baseline (Yang & Pavone 2023) on keypoint balls, with the convex
// hulls of its samples in Euler ZYX (deg^3) and translation (m^3), as the paper measured them.
// A RANSAG status other than success is an error (exit 2, one line), as a failed pipeline is for
// `region`: no valid sample, e.g. for coincident or collinear object points, where P3P never has a
// solution, or for regions that no pose satisfies. Fewer than 4 valid samples: null hull volumes.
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

std::string usage_sample() { return "sample [--trials M] [--seed S]"; }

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

  // A non-ok status is an error for the tool, in the form `region` uses for its pipeline
  // ("pose region: initialization: degenerate geometry: ..."): what, the algorithm, its status, its reason.
  if (!r.ok()) {
    std::string reason = r.message;
    if (r.status == conformal_pose::RansagStatus::NoValidSample && r.p3p_solutions == 0)
      reason += " (no trial had a P3P solution at all: degenerate geometry, e.g. coincident or collinear object points)";
    throw CliError("sample: RANSAG: " + std::string(conformal_pose::to_string(r.status)) +
                   (reason.empty() ? std::string() : ": " + reason));
  }
  if (!r.average.R.allFinite() || !r.average.t.allFinite()) throw CliError("average_pose: result is not finite");

  ojson out;
  out["trials"] = r.trials;
  out["valid"] = r.valid;
  ojson pose;
  pose["R"] = to_json(r.average.R);
  pose["t_m"] = to_json(r.average.t);
  out["average_pose"] = pose;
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
