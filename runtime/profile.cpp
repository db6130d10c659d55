#include "runtime/profile.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>

#include <opencv2/core.hpp>

#include "common/error.h"

namespace mavloc {
namespace {

// One list of the fields, used by Load, ToYaml and the unknown-key check, so
// that a new field cannot be forgotten in one of them.
template <class P, class F>
void VisitFields(P& p, F&& f) {
  f("budget_ms", p.budget_ms);
  f("threads", p.threads);
  f("ring_slots", p.ring_slots);
  f("seed", p.seed);
  f("max_keypoints", p.max_keypoints);
  f("fast_threshold", p.fast_threshold);
  f("candidate_radius_m", p.candidate_radius_m);
  f("max_candidates", p.max_candidates);
  f("candidate_max_heading_diff_deg", p.candidate_max_heading_diff_deg);
  f("candidate_heading_weight_m_per_deg", p.candidate_heading_weight_m_per_deg);
  f("candidate_height_weight", p.candidate_height_weight);
  f("prior_max_age_s", p.prior_max_age_s);
  f("global_candidates", p.global_candidates);
  f("max_db_features_per_cutout", p.max_db_features_per_cutout);
  f("max_matches", p.max_matches);
  f("match_ratio", p.match_ratio);
  f("match_max_distance_bits", p.match_max_distance_bits);
  f("match_mutual", p.match_mutual);
  f("match_kernel", p.match_kernel);
  f("verify_neighbourhood", p.verify_neighbourhood);
  f("verify_homography", p.verify_homography);
  f("verify_homography_px", p.verify_homography_px);
  f("verify_min_matches", p.verify_min_matches);
  f("pool_candidates", p.pool_candidates);
  f("max_ransac_iterations", p.max_ransac_iterations);
  f("reprojection_threshold_px", p.reprojection_threshold_px);
  f("ransac_confidence", p.ransac_confidence);
  f("min_inliers", p.min_inliers);
  f("refine_iterations", p.refine_iterations);
  f("pnp_final_inlier_sigmas", p.pnp_final_inlier_sigmas);
  f("pnp_final_refit_rounds", p.pnp_final_refit_rounds);
  f("pnp_lo_max_points", p.pnp_lo_max_points);
  f("pixel_sigma_px", p.pixel_sigma_px);
  f("monte_carlo_subsets", p.monte_carlo_subsets);
  f("monte_carlo_subset_size", p.monte_carlo_subset_size);
  f("monte_carlo_min_valid", p.monte_carlo_min_valid);
  f("max_position_sigma_m", p.max_position_sigma_m);
  f("max_yaw_sigma_deg", p.max_yaw_sigma_deg);
  f("covariance", p.covariance);
  f("covariance_scale", p.covariance_scale);
  f("model_position_sigma_m", p.model_position_sigma_m);
  f("model_yaw_sigma_deg", p.model_yaw_sigma_deg);
  f("max_distance_to_cutout_m", p.max_distance_to_cutout_m);
  f("max_distance_to_gps_m", p.max_distance_to_gps_m);
  f("pano_height_above_ground_m", p.pano_height_above_ground_m);
  f("min_height_above_ground_m", p.min_height_above_ground_m);
  f("max_height_above_ground_m", p.max_height_above_ground_m);
  f("max_mag_yaw_diff_deg", p.max_mag_yaw_diff_deg);
  f("max_sonar_height_diff_m", p.max_sonar_height_diff_m);
  f("ambiguity_inlier_ratio", p.ambiguity_inlier_ratio);
  f("ambiguity_min_separation_m", p.ambiguity_min_separation_m);
  f("tracking", p.tracking);
  f("vo_max_ransac_iterations", p.vo_max_ransac_iterations);
  f("vo_max_error_px", p.vo_max_error_px);
  f("vo_min_inliers", p.vo_min_inliers);
  f("tracker_gate_chi2", p.tracker_gate_chi2);
  f("tracker_max_rejected_streak", p.tracker_max_rejected_streak);
  f("tracker_gps_sigma_m", p.tracker_gps_sigma_m);
  f("tracker_gps_height_sigma_m", p.tracker_gps_height_sigma_m);
  f("tracker_prior", p.tracker_prior);
  f("tracker_vertical", p.tracker_vertical);
  f("vo_vertical", p.vo_vertical);
  f("tracker_vertical_coupling", p.tracker_vertical_coupling);
  f("fix_tilt_sigma_deg", p.fix_tilt_sigma_deg);
  f("tracker_max_gap_s", p.tracker_max_gap_s);
  f("tracker_max_position_sigma_m", p.tracker_max_position_sigma_m);
  f("tracker_height_gate_chi2", p.tracker_height_gate_chi2);
  f("tracker_max_step_turn_deg", p.tracker_max_step_turn_deg);
  f("tracker_init_min_baseline_m", p.tracker_init_min_baseline_m);
  f("tracker_mag_noise_deg", p.tracker_mag_noise_deg);
  f("tracker_mag_bias_sigma_deg", p.tracker_mag_bias_sigma_deg);
}

std::string Reason(const char* field, const std::string& what) { return std::string(field) + " " + what; }

// Reads one node into a field of the given type; throws on a type mismatch.
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, double* v) {
  if (!n.isReal() && !n.isInt()) throw InputError(path, std::string("key '") + key + "' must be a number");
  *v = static_cast<double>(n);
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, float* v) {
  double d = 0;
  ReadNode(n, path, key, &d);
  *v = static_cast<float>(d);
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, int* v) {
  if (!n.isInt()) throw InputError(path, std::string("key '") + key + "' must be an integer");
  *v = static_cast<int>(n);
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, uint64_t* v) {
  // FileStorage integers are 32-bit: a seed is written as a decimal string
  // or an int; both are accepted.
  if (n.isInt()) {
    const int i = static_cast<int>(n);
    if (i < 0) throw InputError(path, std::string("key '") + key + "' must be >= 0");
    *v = static_cast<uint64_t>(i);
    return;
  }
  if (n.isString()) {
    const std::string s = static_cast<std::string>(n);
    char* end = nullptr;
    const unsigned long long u = std::strtoull(s.c_str(), &end, 10);
    if (!s.empty() && end && *end == '\0') {
      *v = u;
      return;
    }
  }
  throw InputError(path, std::string("key '") + key + "' must be a non-negative integer");
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, std::string* v) {
  if (!n.isString()) throw InputError(path, std::string("key '") + key + "' must be a string");
  *v = static_cast<std::string>(n);
}
void ReadNode(const cv::FileNode& n, const std::string& path, const char* key, bool* v) {
  // YAML true/false reach FileStorage as strings; 0/1 as integers.
  if (n.isInt()) {
    const int i = static_cast<int>(n);
    if (i == 0 || i == 1) {
      *v = i == 1;
      return;
    }
  } else if (n.isString()) {
    const std::string s = static_cast<std::string>(n);
    if (s == "true" || s == "false") {
      *v = s == "true";
      return;
    }
  }
  throw InputError(path, std::string("key '") + key + "' must be true or false");
}

void Emit(std::ostringstream& o, const char* key, double v) { o << key << ": " << v << "\n"; }
void Emit(std::ostringstream& o, const char* key, float v) { o << key << ": " << v << "\n"; }
void Emit(std::ostringstream& o, const char* key, int v) { o << key << ": " << v << "\n"; }
void Emit(std::ostringstream& o, const char* key, uint64_t v) { o << key << ": \"" << v << "\"\n"; }
void Emit(std::ostringstream& o, const char* key, const std::string& v) { o << key << ": \"" << v << "\"\n"; }
void Emit(std::ostringstream& o, const char* key, bool v) { o << key << ": " << (v ? "true" : "false") << "\n"; }

}  // namespace

std::string RuntimeProfile::Check() const {
  auto finite_ge = [](double v, double lo) { return std::isfinite(v) && v >= lo; };
  if (!finite_ge(budget_ms, 0)) return Reason("budget_ms", "must be >= 0 (0 = unlimited)");
  if (threads != 1 && threads != 2) return Reason("threads", "must be 1 or 2");
  if (ring_slots < 2 || ring_slots > 64) return Reason("ring_slots", "must be in [2, 64]");
  if (max_keypoints < 8 || max_keypoints > 65536) return Reason("max_keypoints", "must be in [8, 65536]");
  if (fast_threshold < 1 || fast_threshold > 255) return Reason("fast_threshold", "must be in [1, 255]");
  if (!finite_ge(candidate_radius_m, 0) || candidate_radius_m == 0)
    return Reason("candidate_radius_m", "must be > 0");
  if (max_candidates < 1 || max_candidates > 256) return Reason("max_candidates", "must be in [1, 256]");
  if (!(candidate_max_heading_diff_deg > 0 && candidate_max_heading_diff_deg <= 180))
    return Reason("candidate_max_heading_diff_deg", "must be in (0, 180]");
  if (!finite_ge(candidate_heading_weight_m_per_deg, 0) || candidate_heading_weight_m_per_deg > 10)
    return Reason("candidate_heading_weight_m_per_deg", "must be in [0, 10]");
  if (!finite_ge(candidate_height_weight, 0) || candidate_height_weight > 100)
    return Reason("candidate_height_weight", "must be in [0, 100]");
  if (!finite_ge(prior_max_age_s, 0)) return Reason("prior_max_age_s", "must be >= 0");
  if (global_candidates < 1 || global_candidates > max_candidates)
    return Reason("global_candidates", "must be in [1, max_candidates]");
  if (max_db_features_per_cutout < 16 || max_db_features_per_cutout > (1 << 22))
    return Reason("max_db_features_per_cutout", "must be in [16, 4194304]");
  if (max_matches < 16 || max_matches > (1 << 20)) return Reason("max_matches", "must be in [16, 1048576]");
  if (!(match_ratio > 0 && match_ratio <= 1)) return Reason("match_ratio", "must be in (0, 1]");
  if (match_max_distance_bits < 1 || match_max_distance_bits > 512)
    return Reason("match_max_distance_bits", "must be in [1, 512]");
  if (!(verify_homography_px > 0) || !std::isfinite(verify_homography_px))
    return Reason("verify_homography_px", "must be > 0");
  if (verify_min_matches < 4) return Reason("verify_min_matches", "must be >= 4");
  if (max_ransac_iterations < 1) return Reason("max_ransac_iterations", "must be >= 1");
  if (!(reprojection_threshold_px > 0) || !std::isfinite(reprojection_threshold_px))
    return Reason("reprojection_threshold_px", "must be > 0");
  if (!(ransac_confidence > 0 && ransac_confidence < 1)) return Reason("ransac_confidence", "must be in (0, 1)");
  if (min_inliers < 6) return Reason("min_inliers", "must be >= 6 (a pose and a covariance need them)");
  if (min_inliers > max_matches) return Reason("min_inliers", "must be <= max_matches");
  if (refine_iterations < 0 || refine_iterations > 100) return Reason("refine_iterations", "must be in [0, 100]");
  if (!(pnp_final_inlier_sigmas >= 0 && pnp_final_inlier_sigmas <= 10))
    return Reason("pnp_final_inlier_sigmas", "must be in [0, 10] (0: off)");
  if (pnp_final_refit_rounds < 0 || pnp_final_refit_rounds > 10) return Reason("pnp_final_refit_rounds", "must be in [0, 10]");
  if (pnp_lo_max_points != 0 && (pnp_lo_max_points < 6 || pnp_lo_max_points > max_matches))
    return Reason("pnp_lo_max_points", "must be 0 (all inliers) or in [6, max_matches]");
  if (!(pixel_sigma_px >= 0) || !std::isfinite(pixel_sigma_px))
    return Reason("pixel_sigma_px", "must be >= 0 (0: estimated from the residuals)");
  if (monte_carlo_subsets < 0) return Reason("monte_carlo_subsets", "must be >= 0 (0: analytic only)");
  if (monte_carlo_subset_size < 4) return Reason("monte_carlo_subset_size", "must be >= 4 (EPnP)");
  if (monte_carlo_subset_size > min_inliers)
    return Reason("monte_carlo_subset_size", "must be <= min_inliers");
  if (monte_carlo_min_valid < 2) return Reason("monte_carlo_min_valid", "must be >= 2");
  if (!(max_position_sigma_m > 0)) return Reason("max_position_sigma_m", "must be > 0");
  if (!(max_yaw_sigma_deg > 0)) return Reason("max_yaw_sigma_deg", "must be > 0");
  if (match_kernel != "best" && match_kernel != "avx512" && match_kernel != "avx2" && match_kernel != "portable")
    return Reason("match_kernel", "must be best, avx512, avx2 or portable");
  if (covariance != "analytic" && covariance != "monte_carlo" && covariance != "larger")
    return Reason("covariance", "must be analytic, monte_carlo or larger");
  if (!(covariance_scale > 0) || !std::isfinite(covariance_scale)) return Reason("covariance_scale", "must be > 0");
  if (!(model_position_sigma_m >= 0) || !std::isfinite(model_position_sigma_m))
    return Reason("model_position_sigma_m", "must be >= 0");
  if (!(model_yaw_sigma_deg >= 0) || !std::isfinite(model_yaw_sigma_deg))
    return Reason("model_yaw_sigma_deg", "must be >= 0");
  if (!(max_distance_to_gps_m >= 0) || !std::isfinite(max_distance_to_gps_m))
    return Reason("max_distance_to_gps_m", "must be >= 0 (0: not checked)");
  if (!(max_distance_to_cutout_m > 0)) return Reason("max_distance_to_cutout_m", "must be > 0");
  if (!std::isfinite(pano_height_above_ground_m)) return Reason("pano_height_above_ground_m", "must be finite");
  if (!std::isfinite(min_height_above_ground_m)) return Reason("min_height_above_ground_m", "must be finite");
  if (!(max_height_above_ground_m > min_height_above_ground_m))
    return Reason("max_height_above_ground_m", "must be > min_height_above_ground_m");
  if (!(max_mag_yaw_diff_deg > 0 && max_mag_yaw_diff_deg <= 180))
    return Reason("max_mag_yaw_diff_deg", "must be in (0, 180]");
  if (!(max_sonar_height_diff_m > 0) || std::isnan(max_sonar_height_diff_m))
    return Reason("max_sonar_height_diff_m", "must be > 0 (a large value turns it off)");
  if (!(ambiguity_inlier_ratio >= 0 && ambiguity_inlier_ratio <= 1))
    return Reason("ambiguity_inlier_ratio", "must be in [0, 1]");
  if (!finite_ge(ambiguity_min_separation_m, 0)) return Reason("ambiguity_min_separation_m", "must be >= 0");
  if (vo_max_ransac_iterations < 1) return Reason("vo_max_ransac_iterations", "must be >= 1");
  if (!(vo_max_error_px > 0) || !std::isfinite(vo_max_error_px)) return Reason("vo_max_error_px", "must be > 0");
  if (vo_min_inliers < 8) return Reason("vo_min_inliers", "must be >= 8");
  if (!(tracker_gate_chi2 > 0) || !std::isfinite(tracker_gate_chi2)) return Reason("tracker_gate_chi2", "must be > 0");
  if (tracker_max_rejected_streak < 1 || tracker_max_rejected_streak > 16)
    return Reason("tracker_max_rejected_streak", "must be in [1, 16]");
  if (!(tracker_gps_sigma_m >= 0) || !std::isfinite(tracker_gps_sigma_m))
    return Reason("tracker_gps_sigma_m", "must be >= 0 (0: GPS not used by the tracker)");
  if (!(tracker_gps_height_sigma_m >= 0) || !std::isfinite(tracker_gps_height_sigma_m))
    return Reason("tracker_gps_height_sigma_m", "must be >= 0 (0: no GPS height check)");
  if (!(tracker_max_gap_s > 0)) return Reason("tracker_max_gap_s", "must be > 0");
  if (!(tracker_max_position_sigma_m > 0)) return Reason("tracker_max_position_sigma_m", "must be > 0");
  if (!(tracker_height_gate_chi2 >= 0) || !std::isfinite(tracker_height_gate_chi2))
    return Reason("tracker_height_gate_chi2", "must be >= 0 (0: off)");
  if (!(tracker_max_step_turn_deg > 0 && tracker_max_step_turn_deg <= 180))
    return Reason("tracker_max_step_turn_deg", "must be in (0, 180] (180: off)");
  if (!(tracker_init_min_baseline_m > 0)) return Reason("tracker_init_min_baseline_m", "must be > 0");
  if (!(tracker_mag_noise_deg > 0) || !std::isfinite(tracker_mag_noise_deg))
    return Reason("tracker_mag_noise_deg", "must be > 0");
  if (!(tracker_mag_bias_sigma_deg >= 0) || !std::isfinite(tracker_mag_bias_sigma_deg))
    return Reason("tracker_mag_bias_sigma_deg", "must be >= 0");
  return {};
}

RuntimeProfile RuntimeProfile::Load(const std::string& path) {
  {
    std::ifstream probe(path);
    if (!probe) throw InputError(path, "cannot open the profile");
  }
  cv::FileStorage fs;
  try {
    fs.open(path, cv::FileStorage::READ | cv::FileStorage::FORMAT_YAML);
  } catch (const cv::Exception& e) {
    throw InputError(path, std::string("not valid YAML: ") + e.err);
  }
  if (!fs.isOpened()) throw InputError(path, "not valid YAML");
  RuntimeProfile p;
  std::set<std::string> known;
  VisitFields(p, [&](const char* key, auto& field) {
    known.insert(key);
    const cv::FileNode n = fs[key];
    if (n.empty() || n.isNone()) return;  // absent: the default
    ReadNode(n, path, key, &field);
  });
  const cv::FileNode root = fs.root();
  for (auto it = root.begin(); it != root.end(); ++it) {
    const std::string name = (*it).name();
    if (!known.count(name)) throw InputError(path, "unknown key '" + name + "' (see firmware_cfg/README.md)");
  }
  const std::string why = p.Check();
  if (!why.empty()) throw InputError(path, why);
  return p;
}

std::string RuntimeProfile::ToYaml() const {
  std::ostringstream o;
  o.precision(10);
  o << "%YAML:1.0\n---\n";
  VisitFields(*this, [&](const char* key, const auto& field) { Emit(o, key, field); });
  return o.str();
}

}  // namespace mavloc
