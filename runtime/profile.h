// The runtime profile: every knob of mavloc-localize that a deployment may
// tune (time budget, threads, buffer maxima, thresholds), read once from an
// OpenCV FileStorage YAML file (firmware_cfg/profiles/*.yaml) and validated
// once by Check(). The per-frame path never re-validates. All per-frame
// buffers are sized from the max_* fields at start-up (DESIGN.md "Hot loop").
//
// The defaults below are the documented default profile
// (firmware_cfg/profiles/default.yaml repeats them; firmware_cfg/README.md
// explains each). RANSAC and Monte Carlo defaults follow the seed thesis
// (DESIGN.md "Numbers from the seed").
#pragma once

#include <cstdint>
#include <string>

namespace mavloc {

struct RuntimeProfile {
  // ---- time and threads -------------------------------------------------------
  double budget_ms = 200.0;  // per-frame wall-time budget from capture to pose; 0 = unlimited
  int threads = 2;           // 1: all stages in one thread; 2: capture+undistort+features of
                             // frame k+1 overlap matching+pose of frame k
  int ring_slots = 3;        // prepared frames queued between the two threads (>= 2)
  uint64_t seed = 1;         // RANSAC / Monte Carlo seed; the same seed gives the same poses.csv

  // ---- features (query side) --------------------------------------------------
  int max_keypoints = 1500;  // per frame; also the matcher's query capacity
  int fast_threshold = 12;   // ORB FAST threshold

  // ---- candidates ---------------------------------------------------------------
  double candidate_radius_m = 40.0;  // cutouts within this horizontal distance of the prior
  int max_candidates = 8;            // cutouts matched per frame (the seed used 8 neighbours)
  double candidate_max_heading_diff_deg = 90.0;  // skip cutouts looking farther away from the
                                                 // drone camera's heading (last pose or magnetometer); 180: off
  // Ranking of the candidates: horizontal distance to the prior (m) plus
  // these penalties, so that the views taken from where the drone is and
  // looking where it looks come first (builder/air_views.h).
  double candidate_heading_weight_m_per_deg = 0.15;  // 30 deg off counts as 4.5 m farther
  double candidate_height_weight = 1.0;  // per metre of height difference (sonar height vs view height)
  double prior_max_age_s = 5.0;      // the last pose is a prior only this long
  int global_candidates = 8;         // cutouts taken from the global index without a prior
  // Capacity per cutout (matcher, verification): a cutout with more is
  // matched on its strongest (the builder stores them first). The tiles hold
  // about 1600 per cutout; 1200 matched as well on zurich and small
  // (docs/runtime.md, session 5) for a quarter less matching time.
  int max_db_features_per_cutout = 1200;

  // ---- matching and verification ------------------------------------------------
  int max_matches = 4096;          // pooled 2D-3D matches of one frame (all candidates)
  float match_ratio = 0.85f;       // best < ratio * second best at another place
  int match_max_distance_bits = 64;
  bool match_mutual = true;
  std::string match_kernel = "best";  // best | avx512 | avx2 | portable (runtime/matcher.h; all give the same matches)
  bool verify_neighbourhood = true;        // locality-preserving filter (repetitive facades)
  bool verify_homography = true;           // per-cutout homography RANSAC
  double verify_homography_px = 8.0;       // transfer error threshold; cutouts are piecewise planar
  int verify_min_matches = 6;              // a candidate with fewer verified matches is dropped (firmware_cfg/README.md)
  bool pool_candidates = true;             // one RANSAC over the matches of all candidates;
                                           // false: only the candidate with most verified matches

  // ---- pose ---------------------------------------------------------------------
  int max_ransac_iterations = 1000;
  double reprojection_threshold_px = 2.0;  // the seed's 2 px
  double ransac_confidence = 0.95;         // the seed's 0.95
  int min_inliers = 12;                    // fewer: too_few_inliers
  int refine_iterations = 10;              // LM on the inliers
  double pnp_final_inlier_sigmas = 3.5;    // the final refit's points from the noise (AbsolutePoseOptions); 0: the RANSAC inliers
  int pnp_final_refit_rounds = 3;          // ... selected again and refit this many more times
  int pnp_lo_max_points = 256;             // RANSAC's local optimisation on at most this many inliers; 0: all

  // ---- uncertainty ----------------------------------------------------------------
  double pixel_sigma_px = 1.0;       // image noise of the analytic covariance; 0: estimated from residuals
  int monte_carlo_subsets = 200;     // EPnP subsets for the Monte Carlo covariance (seed: 1000)
  int monte_carlo_subset_size = 8;   // correspondences per subset (the seed's non-minimal 8)
  int monte_carlo_min_valid = 20;    // fewer valid subsets: the Monte Carlo estimate is not trusted
  double max_position_sigma_m = 10.0;  // larger 1-sigma (largest axis): uncertain
  double max_yaw_sigma_deg = 2.5;      // larger yaw 1-sigma: uncertain (firmware_cfg/README.md)
  // Which covariance poses.csv reports: "analytic" (refinement Jacobian),
  // "monte_carlo" (EPnP on inlier subsets, analytic when it is not valid) or
  // "larger" (of the two valid ones, the one with the larger position trace).
  std::string covariance = "larger";
  double covariance_scale = 1.0;       // multiplies the reported covariance (calibration)
  // The tile's own error, common to every match of a fix, added to the
  // reported covariance (after the scale): the panorama pose left by the
  // refinement (median 0.07 m, 0.09 deg on zurich, docs/builder.md) and the
  // facade relief the LOD2 model does not have (recessed windows, cornices),
  // which shifts whole groups of 3D points the same way. Neither averages
  // out over the inliers, so the PnP covariance alone is too small
  // (docs/runtime.md: 27% consistency without, 88% of the good fixes with).
  double model_position_sigma_m = 0.15;
  double model_yaw_sigma_deg = 0.1;

  // ---- plausibility -------------------------------------------------------------
  double max_distance_to_cutout_m = 25.0;
  // A fix farther than this (horizontally) from the frame's GPS fix is
  // implausible: outside the tile's coverage a look-alike is all the search
  // can find. Urban GPS is off by up to ~15 m; 0: not checked.
  double max_distance_to_gps_m = 40.0;  // the seed: never farther from the matched cutout's camera
  double pano_height_above_ground_m = 2.5; // street-level camera height: ground = pano U - this
  double min_height_above_ground_m = -1.0; // a fix lower than ground + this is under the ground
  double max_height_above_ground_m = 120.0;
  double max_mag_yaw_diff_deg = 45.0;      // a fix whose body yaw differs more from the frame's
                                           // magnetometer heading is implausible; 180: off
  double max_sonar_height_diff_m = 2.0;    // a fix whose height above ground differs more from the
                                           // frame's sonar agl_m is implausible (a floor too high or low)
  // Repetitive facades: a second pose found in the first one's outliers with
  // at least this share of its inliers, and farther than the separation,
  // makes the fix ambiguous (status uncertain). 0: off.
  double ambiguity_inlier_ratio = 0.5;
  double ambiguity_min_separation_m = 1.0;

  // ---- tracking (runtime/tracker.h, runtime/odometry.h) -------------------------
  bool tracking = true;                  // VO + filter: a pose for every frame after initialisation
  int vo_max_ransac_iterations = 200;    // five-point LO-RANSAC between consecutive frames
  double vo_max_error_px = 1.5;          // Sampson inlier threshold
  int vo_min_inliers = 15;               // fewer: no VO for the frame (constant-velocity prediction)
  double tracker_gate_chi2 = 16.25;      // a fix is accepted inside this Mahalanobis distance^2 (4 dof, 3 sigma)
  int tracker_max_rejected_streak = 4;   // this many rejected fixes in a row that agree with each other: track lost
  double tracker_gps_sigma_m = 4.0;      // GPS horizontal sigma per axis for the start gate; 0: GPS not used
  bool tracker_prior = true;             // the fused pose is the next frame's candidate prior while tracking
  bool tracker_vertical = true;          // pitch/roll from the vertical vanishing point (runtime/vertical.h)
  bool tracker_vertical_coupling = true; // the tilt correction also moves the VO step (TrackerOptions::vertical_couples_translation)
  double fix_tilt_sigma_deg = 1.0;       // fix tilt vs the frame's vanishing point (runtime/odometry.h); 0: off
  bool vo_vertical = false;              // the VO's rotation constrained by both frames' vanishing points
  double tracker_gps_height_sigma_m = 1.6;  // GPS height check (runtime/tracker.h GpsHeightCheck); 0: off
  double tracker_max_gap_s = 30.0;       // no accepted fix for this long: track lost
  double tracker_max_position_sigma_m = 10.0;  // larger position 1-sigma: track lost (docs/tracking.md, sessions 6 and 9)
  double tracker_height_gate_chi2 = 9.0;       // the height innovation alone (1 dof) also gates a fix; 0: off
  double tracker_max_step_turn_deg = 120.0;    // a VO step turning back more than this is not used (once); 180: off
  double tracker_init_min_baseline_m = 1.5;    // the two initialising fixes at least this far apart
  double tracker_mag_noise_deg = 3.0;    // magnetometer white noise (its bias is estimated)
  double tracker_mag_bias_sigma_deg = 6.0;  // prior sigma of the magnetometer bias

  // Empty if valid, else the reason (names the field).
  std::string Check() const;
  // Reads a YAML file; keys absent from it keep the defaults above. Unknown
  // keys, wrong types and a failing Check() throw InputError(path, what).
  static RuntimeProfile Load(const std::string& path);
  // The profile as YAML text (the default.yaml format), for logs and tests.
  std::string ToYaml() const;
  // Whether the front end samples edges for the vanishing point
  // (runtime/vertical.h): with tracking, for any of its three uses.
  bool UsesVanishingPoint() const {
    return tracking && (tracker_vertical || vo_vertical || fix_tilt_sigma_deg > 0);
  }
};

}  // namespace mavloc
