// The runtime profile: every knob of mavloc-localize that a deployment may
// tune (time budget, threads, buffer maxima, thresholds), read once from an
// OpenCV FileStorage YAML file (firmware_cfg/profiles/*.yaml) and validated
// once by Check(). The per-frame path never re-validates. All per-frame
// buffers are sized from the max_* fields at start-up (docs/design.md#hot-loop).
//
// Every field is declared once, in MAVLOC_PROFILE_FIELDS below, with its
// type, default, valid range, unit and meaning (as PX4 declares its
// parameters). The struct members, the descriptor table ProfileFields(),
// Check(), Load(), ToYaml(), firmware_cfg/profiles/default.yaml and the
// table of firmware_cfg/README.md all come from that list (the last two are
// checked against it by tests/runtime_test.cpp). RANSAC and Monte Carlo
// defaults follow the seed thesis (docs/design.md#numbers-from-the-seed).
#pragma once

#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <variant>

namespace mavloc {

// The valid values of one field. Real and integer fields must be finite and
// inside [lo, hi] (an open end excludes the bound); a choice field must be
// one of `choices` ("a|b|c"); flags and seeds take any value of their type.
struct ProfileRange {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool lo_open = false, hi_open = false;
  const char* choices = nullptr;

  static constexpr ProfileRange Closed(double lo, double hi) { return {lo, hi, false, false, nullptr}; }
  static constexpr ProfileRange AtLeast(double lo) { return {lo, kInf, false, true, nullptr}; }
  static constexpr ProfileRange Above(double lo) { return {lo, kInf, true, true, nullptr}; }
  static constexpr ProfileRange AboveUpTo(double lo, double hi) { return {lo, hi, true, false, nullptr}; }
  static constexpr ProfileRange Open(double lo, double hi) { return {lo, hi, true, true, nullptr}; }
  static constexpr ProfileRange Finite() { return {-kInf, kInf, true, true, nullptr}; }
  static constexpr ProfileRange Any() { return {}; }
  static constexpr ProfileRange OneOf(const char* choices) { return {-kInf, kInf, true, true, choices}; }

  bool Contains(double v) const;
  bool Allows(const std::string& choice) const;
  // "[0, 10]", "> 0", "best, avx512, ...", "finite", "any".
  std::string Text() const;

 private:
  static constexpr double kInf = std::numeric_limits<double>::infinity();
};

// X(group, type, key, default, range, unit, meaning) for every field, in
// file order. Cross-field rules (a count below a capacity, a minimum below
// its maximum) are in RuntimeProfile::Check().
#define MAVLOC_PROFILE_FIELDS(X)                                                                                      \
  X("time and threads", double, budget_ms, 200.0, ProfileRange::AtLeast(0), "ms",                                     \
    "wall-time budget per frame from capture to pose row; 0: unlimited (deterministic runs)")                          \
  X("time and threads", int, threads, 2, ProfileRange::Closed(1, 2), "",                                               \
    "1: every stage in one thread; 2: capture, undistortion and features of frame k+1 overlap matching and pose of "  \
    "frame k")                                                                                                          \
  X("time and threads", int, ring_slots, 3, ProfileRange::Closed(2, 64), "frames",                                    \
    "prepared frames queued between the two threads")                                                                  \
  X("time and threads", int, max_memory_mb, 1024, ProfileRange::Closed(16, 1048576), "MiB",                           \
    "the buffers sized at start-up from the maxima below and the camera (ProfileMemoryBytes) may need at most this "  \
    "much; more: refused at start")                                                                                   \
  X("time and threads", uint64_t, seed, 1, ProfileRange::Any(), "",                                                    \
    "RANSAC and Monte Carlo seed, written as a string (FileStorage integers are 32-bit); each frame's generator is "   \
    "derived from (seed, frame_id), so the same seed gives the same poses.csv")                                        \
  X("features", int, max_keypoints, 1500, ProfileRange::Closed(8, 65536), "features",                                 \
    "query features per frame; the matcher's and the odometry's buffers are sized from it")                           \
  X("features", int, fast_threshold, 12, ProfileRange::Closed(1, 255), "grey levels", "FAST corner threshold")          \
  X("candidates", double, candidate_radius_m, 40.0, ProfileRange::Above(0), "m",                                      \
    "cutouts whose camera lies within this horizontal distance of the prior are candidates")                           \
  X("candidates", int, max_candidates, 8, ProfileRange::Closed(1, 256), "cutouts",                                    \
    "candidates matched per frame, best ranked first (the seed used 8 neighbours)")                                   \
  X("candidates", double, candidate_max_heading_diff_deg, 90.0, ProfileRange::AboveUpTo(0, 180), "deg",               \
    "cutouts whose optical axis points farther (horizontally) from the drone camera's heading are skipped; the "      \
    "heading is the last pose's, else the magnetometer's plus the mounting, else unknown (no filter); 180: off")      \
  X("candidates", double, candidate_heading_weight_m_per_deg, 0.15, ProfileRange::Closed(0, 10), "m/deg",             \
    "ranking: candidates are ordered by horizontal distance to the prior plus this many metres per degree between "   \
    "their optical axis and the drone camera's heading (when known)")                                                  \
  X("candidates", double, candidate_height_weight, 1.0, ProfileRange::Closed(0, 100), "m/m",                           \
    "ranking: plus this many metres per metre between the candidate's height above ground and the drone's (the "      \
    "sonar's agl_m, when known)")                                                                                      \
  X("candidates", double, prior_max_age_s, 5.0, ProfileRange::AtLeast(0), "s",                                          \
    "the last pose is the prior only this long")                                                                       \
  X("candidates", int, global_candidates, 8, ProfileRange::Closed(1, 256), "cutouts",                                  \
    "candidates taken from the tile's global index without a prior (at most max_candidates)")                         \
  X("candidates", int, max_db_features_per_cutout, 1200, ProfileRange::Closed(16, 4194304), "features",               \
    "capacity per cutout; a cutout with more is matched on its first ones (the builder stores the strongest first)")  \
  X("matching and verification", int, max_matches, 4096, ProfileRange::Closed(16, 1048576), "matches",                \
    "pooled matches of one frame over all candidates (matcher output, verification, RANSAC capacity)")                \
  X("matching and verification", float, match_ratio, 0.85f, ProfileRange::AboveUpTo(0, 1), "",                        \
    "ratio test: best distance below this times the best at another place of the cutout")                             \
  X("matching and verification", int, match_max_distance_bits, 64, ProfileRange::Closed(1, 512), "bits",              \
    "absolute Hamming distance threshold")                                                                             \
  X("matching and verification", bool, match_mutual, true, ProfileRange::Any(), "", "mutual best-match check")         \
  X("matching and verification", std::string, match_kernel, "best",                                                    \
    ProfileRange::OneOf("best|avx512|avx2|neon|portable"), "",                                                         \
    "Hamming kernel: best (what the CPU has), or one pinned (a kernel the CPU lacks falls back to the next one "      \
    "down); all give the same matches")                                                                                \
  X("matching and verification", bool, verify_neighbourhood, true, ProfileRange::Any(), "",                           \
    "locality-preserving neighbourhood filter per candidate (repetitive facades)")                                    \
  X("matching and verification", bool, verify_homography, true, ProfileRange::Any(), "",                              \
    "homography LO-RANSAC per candidate")                                                                              \
  X("matching and verification", double, verify_homography_px, 8.0, ProfileRange::Above(0), "px",                    \
    "its transfer-error threshold (loose: cutouts are only piecewise planar)")                                        \
  X("matching and verification", int, verify_min_matches, 6, ProfileRange::AtLeast(4), "matches",                     \
    "a candidate with fewer verified matches contributes none; the pooled PnP, not each candidate, must reach "      \
    "min_inliers")                                                                                                     \
  X("matching and verification", bool, pool_candidates, true, ProfileRange::Any(), "",                                \
    "one PnP RANSAC over the matches of all candidates; false: the candidate with most verified matches only")       \
  X("pose", int, max_ransac_iterations, 1000, ProfileRange::Closed(1, 100000), "iterations", "PnP LO-RANSAC iteration cap")   \
  X("pose", double, reprojection_threshold_px, 2.0, ProfileRange::Above(0), "px", "PnP inlier threshold (the seed's)")   \
  X("pose", double, ransac_confidence, 0.95, ProfileRange::Open(0, 1), "", "PnP RANSAC confidence (the seed's)")       \
  X("pose", int, min_inliers, 12, ProfileRange::AtLeast(6), "matches",                                                   \
    "fewer PnP inliers: too_few_inliers (a pose and a covariance need at least 6)")                                   \
  X("pose", int, refine_iterations, 10, ProfileRange::Closed(0, 100), "iterations", "LM iterations on the final inliers") \
  X("pose", double, pnp_final_inlier_sigmas, 3.5, ProfileRange::Closed(0, 10), "sigma",                               \
    "the final refit takes every match within max(threshold, this many sigma) of the pose, sigma estimated from the " \
    "residuals under the threshold (TruncatedRayleighSigma, common/absolute_pose.h); 0: the RANSAC inliers")          \
  X("pose", int, pnp_final_refit_rounds, 3, ProfileRange::Closed(0, 10), "rounds",                                     \
    "the final set is selected again around the refitted pose and refit this many more times")                        \
  X("pose", int, pnp_lo_max_points, 256, ProfileRange::AtLeast(0), "matches",                                           \
    "RANSAC's local optimisation runs on an evenly strided subset of at most this many inliers (0 or 6 to "          \
    "max_matches); the final refit always uses all. 0: all inliers")                                                  \
  X("uncertainty", double, pixel_sigma_px, 1.0, ProfileRange::AtLeast(0), "px",                                        \
    "image noise (1 sigma) of the analytic covariance; 0: estimated from the inlier residuals")                        \
  X("uncertainty", int, monte_carlo_subsets, 200, ProfileRange::Closed(0, 100000), "subsets",                                 \
    "EPnP subsets for the Monte Carlo covariance (the seed used 1000); 0: analytic only")                             \
  X("uncertainty", int, monte_carlo_subset_size, 8, ProfileRange::AtLeast(4), "matches",                               \
    "correspondences per subset (the seed's non-minimal 8; at most min_inliers)")                                     \
  X("uncertainty", int, monte_carlo_min_valid, 20, ProfileRange::AtLeast(2), "subsets",                                \
    "fewer valid subsets: the Monte Carlo covariance is not trusted (the seed's 20)")                                 \
  X("uncertainty", double, max_position_sigma_m, 10.0, ProfileRange::Above(0), "m",                                    \
    "largest position standard deviation (any axis) of an ok fix; larger: uncertain")                                 \
  X("uncertainty", double, max_yaw_sigma_deg, 2.5, ProfileRange::Above(0), "deg",                                      \
    "largest yaw standard deviation of an ok fix; larger: uncertain (right fixes stay well below it, the gross ones " \
    "with a handful of inliers in one part of the image do not)")                                                     \
  X("uncertainty", std::string, covariance, "larger", ProfileRange::OneOf("analytic|monte_carlo|larger"), "",         \
    "reported covariance: analytic (refinement Jacobian), monte_carlo (EPnP on inlier subsets; analytic when it is "  \
    "not valid), or larger (of the valid ones, the larger position trace)")                                           \
  X("uncertainty", double, covariance_scale, 1.0, ProfileRange::Above(0), "",                                          \
    "factor on the reported covariance (calibration against measured consistency)")                                   \
  X("uncertainty", double, model_position_sigma_m, 0.15, ProfileRange::AtLeast(0), "m",                                \
    "the tile's own error, added as variance to E, N and U of every fix: the panorama pose left by the refinement "   \
    "and the facade relief the LOD2 model lacks; common to all matches of a fix, so the PnP covariance lacks it")     \
  X("uncertainty", double, model_yaw_sigma_deg, 0.1, ProfileRange::AtLeast(0), "deg",                                  \
    "the same for yaw (the refinement's rotation residual)")                                                          \
  X("plausibility", double, max_distance_to_cutout_m, 25.0, ProfileRange::Above(0), "m",                               \
    "a fix farther from the matched cutout's camera is implausible (the seed's rule)")                                \
  X("plausibility", double, max_distance_to_gps_m, 40.0, ProfileRange::AtLeast(0), "m",                                \
    "a fix farther (horizontally) from the frame's GPS fix is implausible: outside the tile's coverage the search "   \
    "finds only look-alikes. Urban GPS is off by up to about 15 m; 0: not checked")                                   \
  X("plausibility", double, pano_height_above_ground_m, 2.5, ProfileRange::Finite(), "m",                              \
    "street-level camera height: ground = panorama U minus this")                                                     \
  X("plausibility", double, min_height_above_ground_m, -1.0, ProfileRange::Finite(), "m",                              \
    "a fix lower than ground plus this is under the ground: implausible")                                             \
  X("plausibility", double, max_height_above_ground_m, 120.0, ProfileRange::Finite(), "m",                             \
    "a fix higher above ground is implausible (above min_height_above_ground_m)")                                     \
  X("plausibility", double, max_mag_yaw_diff_deg, 45.0, ProfileRange::AboveUpTo(0, 180), "deg",                        \
    "a fix whose body yaw differs more from the frame's mag_yaw_deg is implausible (repetitive facades give "        \
    "confident fixes looking the wrong way); 180: off")                                                               \
  X("plausibility", double, max_sonar_height_diff_m, 2.0, ProfileRange::Above(0), "m",                                 \
    "a fix whose height above ground differs more from the frame's sonar agl_m is implausible (one floor too high "   \
    "or low on a window grid); a large value turns it off")                                                           \
  X("plausibility", double, ambiguity_inlier_ratio, 0.5, ProfileRange::Closed(0, 1), "",                               \
    "RANSAC runs again on the first pose's outliers; a second pose with at least this share of its inliers, farther " \
    "than ambiguity_min_separation_m, makes the fix uncertain (a repetitive facade supports two poses); 0: off")      \
  X("plausibility", double, ambiguity_min_separation_m, 1.0, ProfileRange::AtLeast(0), "m",                            \
    "how far apart two poses must be to count as two")                                                                \
  X("tracking", bool, tracking, true, ProfileRange::Any(), "",                                                          \
    "visual odometry between consecutive frames fused with the global fixes and the magnetometer in a 4-DoF filter: " \
    "every frame after initialisation gets a pose (docs/tracking.md); false: global fixes only")                      \
  X("tracking", int, vo_max_ransac_iterations, 200, ProfileRange::Closed(1, 100000), "iterations",                            \
    "five-point LO-RANSAC iterations between consecutive frames")                                                     \
  X("tracking", double, vo_max_error_px, 1.5, ProfileRange::Above(0), "px",                                             \
    "Sampson-error inlier threshold of the visual odometry (taken as 3 sigma of its residual)")                       \
  X("tracking", int, vo_min_inliers, 15, ProfileRange::AtLeast(8), "matches",                                           \
    "fewer VO inliers: the frame is predicted at constant velocity")                                                  \
  X("tracking", double, tracker_gate_chi2, 16.25, ProfileRange::Above(0), "",                                           \
    "a global fix is accepted inside this squared Mahalanobis distance of the prediction (4 dof, 3 sigma)")            \
  X("tracking", int, tracker_max_rejected_streak, 4, ProfileRange::Closed(1, 16), "fixes",                             \
    "this many rejected fixes in a row that agree with each other: the track, not the fixes, is wrong; it is lost "   \
    "and the next fix starts it again. Rejected fixes that disagree (look-alikes) do not end a track")                \
  X("tracking", double, tracker_gps_sigma_m, 4.0, ProfileRange::AtLeast(0), "m",                                        \
    "horizontal 1-sigma per axis of the GPS fix; a fix that starts a track must lie inside the GPS gate (2 dof, "     \
    "99.73%) when the frame has GPS. 0: the tracker does not use GPS")                                                \
  X("tracking", double, tracker_gps_height_sigma_m, 1.6, ProfileRange::AtLeast(0), "m",                                \
    "1-sigma of the GPS height's change over a few seconds; a fix whose GPS-minus-fix height departs more than 3 "   \
    "sigma from the median of the last passing fixes is a vertical look-alike and rejected (runtime/tracker.h "       \
    "GpsHeightCheck). 0: off")                                                                                         \
  X("tracking", bool, tracker_prior, true, ProfileRange::Any(), "",                                                     \
    "while tracking, the fused pose is the next frame's prior for the candidates; false: the last fix for "          \
    "prior_max_age_s, then GPS")                                                                                       \
  X("tracking", bool, tracker_vertical, true, ProfileRange::Any(), "",                                                  \
    "pitch and roll from the frame's vertical vanishing point (runtime/vertical.h) fused into the tracker's tilt")    \
  X("tracking", bool, tracker_vertical_coupling, true, ProfileRange::Any(), "",                                         \
    "the tilt correction also moves the frame's VO step along the five-point's rotation/translation correlation, so " \
    "a climb taken for a pitch comes back as a climb (TrackerOptions::vertical_couples_translation)")                 \
  X("tracking", double, fix_tilt_sigma_deg, 1.0, ProfileRange::Closed(0, 90), "deg",                                    \
    "while tracking, a global fix whose up vector is farther than 3 sigma (2 dof) from the frame's vanishing point "  \
    "is implausible (sigma: the vanishing point's, the fix's yaw sigma and this); 0: off")                            \
  X("tracking", bool, vo_vertical, false, ProfileRange::Any(), "",                                                      \
    "both frames' vanishing points as two residuals in the VO's final refinement (measured neutral, left off)")       \
  X("tracking", double, tracker_max_gap_s, 30.0, ProfileRange::Above(0), "s", "no accepted fix for this long: the track is lost") \
  X("tracking", double, tracker_max_position_sigma_m, 10.0, ProfileRange::Above(0), "m",                               \
    "a larger position 1-sigma (largest axis) of the filter: the track is lost")                                      \
  X("tracking", double, tracker_height_gate_chi2, 9.0, ProfileRange::AtLeast(0), "",                                    \
    "the height innovation alone is also gated (1 dof, 3 sigma): a fix one storey off and right otherwise passes "   \
    "the 4-dof gate; 0: off")                                                                                          \
  X("tracking", double, tracker_max_step_turn_deg, 120.0, ProfileRange::AboveUpTo(0, 180), "deg",                      \
    "a VO step turning back by more than this from the last one (both faster than 1 m/s) is taken for a failed "     \
    "five-point and the frame is predicted without VO; never twice in a row. 180: off")                               \
  X("tracking", double, tracker_init_min_baseline_m, 1.5, ProfileRange::Above(0), "m",                                 \
    "the two fixes that start a track at least this far apart (the VO scale)")                                         \
  X("tracking", double, tracker_mag_noise_deg, 3.0, ProfileRange::Above(0), "deg",                                      \
    "magnetometer white noise (1 sigma); its constant bias is estimated by the filter")                               \
  X("tracking", double, tracker_mag_bias_sigma_deg, 6.0, ProfileRange::AtLeast(0), "deg",                               \
    "prior 1-sigma of the magnetometer bias")                                                                          \
  X("tracking", double, tracker_vo_step_sigma, 0.05, ProfileRange::Closed(0, 1), "",                                    \
    "relative 1-sigma of a VO step's length beyond its own covariance (dead-reckoning growth)")                       \
  X("tracking", double, tracker_scale_walk_per_sqrt_s, 0.01, ProfileRange::Closed(0, 1), "1/sqrt(s)",                  \
    "relative random walk of the VO scale")                                                                            \
  X("tracking", double, tracker_position_walk_m_per_sqrt_s, 0.05, ProfileRange::Closed(0, 10), "m/sqrt(s)",           \
    "random walk of the position beyond the VO's")                                                                     \
  X("tracking", double, tracker_yaw_walk_deg_per_sqrt_s, 0.1, ProfileRange::Closed(0, 10), "deg/sqrt(s)",             \
    "random walk of the yaw beyond the VO's")

struct RuntimeProfile {
#define MAVLOC_PROFILE_MEMBER(group, type, key, value, range, unit, meaning) type key = value;
  MAVLOC_PROFILE_FIELDS(MAVLOC_PROFILE_MEMBER)
#undef MAVLOC_PROFILE_MEMBER

  // Empty if valid, else the reason (names the field).
  std::string Check() const;
  // Reads a YAML file; keys absent from it keep the defaults. Unknown keys,
  // wrong types and a failing Check() throw InputError(path, what).
  static RuntimeProfile Load(const std::string& path);
  // Sets one field from text (a command-line override). The text must be of
  // the field's type, whole: an integer for int fields and the seed (>= 0),
  // a finite number for reals, true/false, a string; the range is Check()'s.
  // Empty if set, else the reason (names the key and the text).
  std::string Set(const std::string& key, const std::string& text);
  // The profile as YAML text (the default.yaml format: sections, and each
  // field's unit and range as a comment).
  std::string ToYaml() const;
  // Whether the front end samples edges for the vanishing point
  // (runtime/vertical.h): with tracking, for any of its three uses.
  bool UsesVanishingPoint() const {
    return tracking && (tracker_vertical || vo_vertical || fix_tilt_sigma_deg > 0);
  }
};

// The memory the profile's maxima and a camera of width x height pixels
// need at start-up, in bytes: the buffers sized from them (the candidates'
// keypoint spans, the match, keypoint and ring buffers, the frame images and
// undistortion maps) plus the program itself. Per-unit costs measured with
// /usr/bin/time on mavloc-localize, each maximum raised alone; an upper
// estimate (the mapped tile is not counted: its pages are the file's).
struct ProfileMemory {
  double candidate_spans = 0;  // 8 bytes per (max_candidates x max_db_features_per_cutout)
  double matches = 0;          // per max_matches
  double keypoints = 0;        // per max_keypoints, per ring slot and for the solver
  double images = 0;           // per pixel of the camera
  double program = 0;          // code, libraries, the tile's index
  double total() const { return candidate_spans + matches + keypoints + images + program; }
  // The largest term and what it is ("max_candidates x max_db_features_per_cutout").
  std::string Largest() const;
};
ProfileMemory ProfileMemoryBytes(const RuntimeProfile& profile, int width, int height);
// Empty if ProfileMemoryBytes is within max_memory_mb, else the reason.
std::string CheckProfileMemory(const RuntimeProfile& profile, int width, int height);

// One row of the descriptor table.
struct ProfileField {
  using Member = std::variant<double RuntimeProfile::*, float RuntimeProfile::*, int RuntimeProfile::*,
                              uint64_t RuntimeProfile::*, bool RuntimeProfile::*, std::string RuntimeProfile::*>;
  const char* group;
  const char* key;
  Member member;
  ProfileRange range;
  const char* unit;
  const char* meaning;

  // The field's value as text ("200", "0.85", "true", "best", "1").
  std::string ValueText(const RuntimeProfile& profile) const;
};

// Every field, in file order.
std::span<const ProfileField> ProfileFields();

// The fields as a Markdown table (key, default, range, unit, meaning), the
// one in firmware_cfg/README.md.
std::string ProfileMarkdownTable();

}  // namespace mavloc
