// Which option of which component each profile field sets: one table of
// member-pointer pairs per component option struct, applied by one generic
// function (OptionsFromProfile), so no component has a copy function of
// its own and a field is bound in exactly one place.
//
// What is not a plain copy stays with the code that builds the component
// (runtime/localizer.cpp, runtime/odometry.cpp): a kernel name turned into
// its enum, a threshold that also sets a sigma, values that come from the
// camera or the tile.
#pragma once

#include <tuple>

#include "common/absolute_pose.h"
#include "common/pose_covariance.h"
#include "runtime/matcher.h"
#include "runtime/odometry.h"
#include "runtime/profile.h"
#include "runtime/tracker.h"
#include "runtime/verification.h"

namespace mavloc {

// profile.*from -> options.*to, or options.*outer.*inner for a nested option.
template <class From, class Options, class To>
struct ProfileBinding {
  From RuntimeProfile::*from;
  To Options::*to;
  void Apply(const RuntimeProfile& p, Options* o) const { o->*to = static_cast<To>(p.*from); }
};
template <class From, class Options, class Outer, class To>
struct NestedProfileBinding {
  From RuntimeProfile::*from;
  Outer Options::*outer;
  To Outer::*to;
  void Apply(const RuntimeProfile& p, Options* o) const { (o->*outer).*to = static_cast<To>(p.*from); }
};
template <class From, class Options, class To>
constexpr ProfileBinding<From, Options, To> Bind(From RuntimeProfile::*from, To Options::*to) {
  return {from, to};
}
template <class From, class Options, class Outer, class To>
constexpr NestedProfileBinding<From, Options, Outer, To> Bind(From RuntimeProfile::*from, Outer Options::*outer,
                                                              To Outer::*to) {
  return {from, outer, to};
}

// The binding table of each option struct.
template <class Options>
struct ProfileBindings;

template <>
struct ProfileBindings<MatcherOptions> {
  static constexpr auto kTable = std::make_tuple(
      Bind(&RuntimeProfile::match_ratio, &MatcherOptions::ratio),
      Bind(&RuntimeProfile::match_mutual, &MatcherOptions::mutual_check),
      Bind(&RuntimeProfile::match_max_distance_bits, &MatcherOptions::max_distance_bits),
      Bind(&RuntimeProfile::max_keypoints, &MatcherOptions::max_query),
      Bind(&RuntimeProfile::max_db_features_per_cutout, &MatcherOptions::max_db_per_cutout));
};

template <>
struct ProfileBindings<VerificationOptions> {
  static constexpr auto kTable = std::make_tuple(
      Bind(&RuntimeProfile::verify_neighbourhood, &VerificationOptions::neighbourhood_check),
      Bind(&RuntimeProfile::verify_homography, &VerificationOptions::homography_check),
      Bind(&RuntimeProfile::verify_homography_px, &VerificationOptions::homography_threshold_px),
      Bind(&RuntimeProfile::verify_min_matches, &VerificationOptions::min_inliers),
      Bind(&RuntimeProfile::max_matches, &VerificationOptions::max_matches),
      Bind(&RuntimeProfile::seed, &VerificationOptions::seed));
};

template <>
struct ProfileBindings<AbsolutePoseOptions> {
  static constexpr auto kTable = std::make_tuple(
      Bind(&RuntimeProfile::reprojection_threshold_px, &AbsolutePoseOptions::max_reprojection_error_px),
      Bind(&RuntimeProfile::ransac_confidence, &AbsolutePoseOptions::ransac, &RansacOptions::confidence),
      Bind(&RuntimeProfile::max_ransac_iterations, &AbsolutePoseOptions::ransac, &RansacOptions::max_iterations),
      Bind(&RuntimeProfile::refine_iterations, &AbsolutePoseOptions::final_refine_iterations),
      Bind(&RuntimeProfile::pnp_final_inlier_sigmas, &AbsolutePoseOptions::final_inlier_sigmas),
      Bind(&RuntimeProfile::pnp_final_refit_rounds, &AbsolutePoseOptions::final_refit_rounds),
      Bind(&RuntimeProfile::pnp_lo_max_points, &AbsolutePoseOptions::lo_max_points));
};

template <>
struct ProfileBindings<MonteCarloCovarianceOptions> {
  static constexpr auto kTable = std::make_tuple(
      Bind(&RuntimeProfile::monte_carlo_subsets, &MonteCarloCovarianceOptions::num_subsets),
      Bind(&RuntimeProfile::monte_carlo_subset_size, &MonteCarloCovarianceOptions::subset_size),
      Bind(&RuntimeProfile::monte_carlo_min_valid, &MonteCarloCovarianceOptions::min_valid_subsets));
};

template <>
struct ProfileBindings<TrackerOptions> {
  static constexpr auto kTable = std::make_tuple(
      Bind(&RuntimeProfile::tracker_gate_chi2, &TrackerOptions::gate_chi2),
      Bind(&RuntimeProfile::tracker_max_rejected_streak, &TrackerOptions::max_rejected_streak),
      Bind(&RuntimeProfile::tracker_gps_sigma_m, &TrackerOptions::gps_sigma_m),
      Bind(&RuntimeProfile::tracker_gps_height_sigma_m, &TrackerOptions::gps_height_sigma_m),
      Bind(&RuntimeProfile::tracker_max_gap_s, &TrackerOptions::max_gap_s),
      Bind(&RuntimeProfile::tracker_max_position_sigma_m, &TrackerOptions::max_position_sigma_m),
      Bind(&RuntimeProfile::tracker_height_gate_chi2, &TrackerOptions::height_gate_chi2),
      Bind(&RuntimeProfile::tracker_max_step_turn_deg, &TrackerOptions::max_step_turn_deg),
      Bind(&RuntimeProfile::tracker_init_min_baseline_m, &TrackerOptions::init_min_baseline_m),
      Bind(&RuntimeProfile::tracker_mag_noise_deg, &TrackerOptions::mag_noise_deg),
      Bind(&RuntimeProfile::tracker_mag_bias_sigma_deg, &TrackerOptions::mag_bias_sigma_deg),
      Bind(&RuntimeProfile::tracker_vo_step_sigma, &TrackerOptions::vo_step_sigma),
      Bind(&RuntimeProfile::tracker_scale_walk_per_sqrt_s, &TrackerOptions::scale_walk_per_sqrt_s),
      Bind(&RuntimeProfile::tracker_position_walk_m_per_sqrt_s, &TrackerOptions::position_walk_m_per_sqrt_s),
      Bind(&RuntimeProfile::tracker_yaw_walk_deg_per_sqrt_s, &TrackerOptions::yaw_walk_deg_per_sqrt_s),
      Bind(&RuntimeProfile::model_position_sigma_m, &TrackerOptions::model_position_sigma_m),
      Bind(&RuntimeProfile::model_yaw_sigma_deg, &TrackerOptions::model_yaw_sigma_deg),
      Bind(&RuntimeProfile::tracker_vertical_coupling, &TrackerOptions::vertical_couples_translation));
};

template <>
struct ProfileBindings<OdometryOptions> {
  static constexpr auto kTable = std::make_tuple(
      Bind(&RuntimeProfile::vo_max_error_px, &OdometryOptions::relative, &RelativePoseOptions::max_error_px),
      Bind(&RuntimeProfile::vo_min_inliers, &OdometryOptions::relative, &RelativePoseOptions::min_inliers));
};

// The component's options: its own defaults, then every bound profile field.
template <class Options>
Options OptionsFromProfile(const RuntimeProfile& profile) {
  Options o;
  std::apply([&](const auto&... binding) { (binding.Apply(profile, &o), ...); }, ProfileBindings<Options>::kTable);
  return o;
}

}  // namespace mavloc
