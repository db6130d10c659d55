#include "runtime/localizer.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>

#include <Eigen/Eigenvalues>
#include <opencv2/imgproc.hpp>

#include "common/error.h"
#include "common/random.h"
#include "runtime/profile_bindings.h"

namespace mavloc {

// ---- shared helpers -------------------------------------------------------------

FeatureType QueryFeatureTypeForTile(const TileReader& tile) {
  if (tile.num_features() == 0 || tile.descriptor_type() == fb::DescriptorType::None)
    throw InputError(tile.path(), "the tile holds no features: nothing to match against");
  switch (tile.descriptor_type()) {
    case fb::DescriptorType::OrbBinary: return FeatureType::kOrb;
    default:
      throw InputError(tile.path(), std::string("descriptor type '") + DescriptorTypeName(tile.descriptor_type()) +
                                        "' is not extracted by the runtime (orb only)");
  }
}

namespace {

// Bytes compared per descriptor: the used bytes rounded up to 8 (the
// matcher's 64-bit popcounts; padding bytes are zero on both sides).
int ComparedBytes(FeatureType type) { return (DescriptorBytes(type) + 7) / 8 * 8; }

uint64_t FrameSeed(uint64_t seed, long long frame_id) {
  uint64_t s = seed ^ (static_cast<uint64_t>(frame_id) * 0xD1B54A32D192ED03ull);
  RandomU64(s);
  return s;
}

int Hamming(const uint8_t* a, const uint8_t* b, int bytes) {
  int d = 0;
  for (int i = 0; i < bytes; i += 8) {
    uint64_t x, y;
    std::memcpy(&x, a + i, 8);
    std::memcpy(&y, b + i, 8);
    d += std::popcount(x ^ y);
  }
  return d;
}

}  // namespace

const char* PriorKindName(PriorKind kind) {
  switch (kind) {
    case PriorKind::kNone: return "none";
    case PriorKind::kLastPose: return "last_pose";
    case PriorKind::kGps: return "gps";
    case PriorKind::kGlobal: return "global";
    case PriorKind::kGpsOutsideTile: return "gps_outside_tile";
  }
  return "?";
}

// ---- front end --------------------------------------------------------------------

FeatureOptions QueryFeatureOptionsForTile(const TileReader& tile) {
  FeatureOptions fo;
  fo.type = QueryFeatureTypeForTile(tile);
  const TileFeaturePreprocessing& p = tile.feature_preprocessing();
  fo.contrast_clip = p.contrast_clip;
  fo.contrast_tile_px = static_cast<int>(p.contrast_tile_px);
  fo.presmooth_sigma_px = p.presmooth_sigma_px;
  fo.local_norm_sigma_px = p.local_norm_sigma_px;
  fo.local_norm_floor = p.local_norm_floor;
  fo.upright = p.upright;
  const std::string why = fo.Check();
  if (!why.empty()) throw InputError(tile.path(), "feature preprocessing the runtime cannot do: " + why);
  return fo;
}

GpsFix GpsFixInWorld(const TileGeoTransform& transform, const PreparedFrame& frame, Vec3* world) {
  if (!frame.gps_lat_deg || !frame.gps_lon_deg) return GpsFix::kNone;
  const double height = frame.gps_height_m.value_or(transform.default_height_m);
  return transform.WorldFromWgs84(*frame.gps_lat_deg, *frame.gps_lon_deg, height, world) ? GpsFix::kInTile
                                                                                        : GpsFix::kOutsideTile;
}

FrontEnd::FrontEnd(const CameraInfo& camera, const RuntimeProfile& profile, const FeatureOptions& tile_features)
    : camera_(camera), undistorted_(camera.camera.Undistorted()), budget_ms_(profile.budget_ms) {
  const std::string why = profile.Check();
  if (!why.empty()) throw InputError("profile", why);
  FeatureOptions fo = tile_features;
  fo.max_keypoints = profile.max_keypoints;
  fo.fast_threshold = profile.fast_threshold;
  const PinholeCamera& c = camera_.camera;
  extractor_ = std::make_unique<FeatureExtractor>(fo, c.width, c.height);
  if (profile.UsesVanishingPoint()) vertical_ = std::make_unique<VerticalEdgeSampler>(c.width, c.height);
  undistorted_image_.create(c.height, c.width, CV_8UC1);
  if (c.HasDistortion()) {
    cv::Mat map_x, map_y;
    c.UndistortionMaps(undistorted_, &map_x, &map_y);
    undistort_ = std::make_unique<RemapTable>(map_x, map_y, c.width, c.height);
    // Pixels that map outside the raw image are black after remap; their
    // edge would make features. Mask them, with a margin for the descriptor.
    const cv::Mat ones(c.height, c.width, CV_8UC1, cv::Scalar(255));
    undistort_->Apply(ones, &mask_, 0);
    cv::erode(mask_, mask_, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(9, 9)), cv::Point(-1, -1), 2);
  }
}

FrontEnd::~FrontEnd() = default;

void FrontEnd::Prepare(FrameRead read, const Frame& frame, PreparedFrame* out) {
  out->frame_id = frame.frame_id;
  out->t_s = frame.t_s;
  out->gps_lat_deg = frame.gps_lat_deg;
  out->gps_lon_deg = frame.gps_lon_deg;
  out->gps_height_m = frame.gps_height_m;
  out->mag_yaw_deg = frame.mag_yaw_deg;
  out->agl_m = frame.agl_m;
  out->bad = false;
  out->over_budget = false;
  out->message.clear();
  out->captured = frame.captured;
  out->deadline = Deadline::After(frame.captured, budget_ms_);
  out->times = StageTimes{};
  out->times[Stage::kCapture] = frame.capture_ms;
  out->features.Clear(extractor_->options().type);
  out->vertical_edges.Clear();

  if (read != FrameRead::kFrame || frame.gray.empty()) {
    out->bad = true;
    out->message = frame.message.empty() ? "no image" : frame.message;
    return;
  }
  const PinholeCamera& c = camera_.camera;
  if (frame.gray.cols != c.width || frame.gray.rows != c.height) {
    out->bad = true;
    char buf[256];
    std::snprintf(buf, sizeof buf, "frame %lld is %dx%d but the camera (camera.yaml) is %dx%d", frame.frame_id,
                  frame.gray.cols, frame.gray.rows, c.width, c.height);
    out->message = buf;
    return;
  }
  if (out->deadline.Passed()) {
    out->over_budget = true;
    return;
  }
  StageClock clock;
  try {
    const cv::Mat* image = &frame.gray;
    if (undistort_) {
      undistort_->Apply(frame.gray, &undistorted_image_, 0);
      image = &undistorted_image_;
    }
    clock.Lap(&out->times, Stage::kUndistort);
    if (out->deadline.Passed()) {
      out->over_budget = true;
      return;
    }
    extractor_->Extract(*image, mask_, &out->features);
    if (vertical_) {
      // Sized on the slot's first frame; the same size afterwards.
      if (out->vertical_edges.samples.size() != vertical_->capacity())
        out->vertical_edges.Reserve(c.width, c.height, vertical_->options().cell_px);
      vertical_->Sample(*image, mask_, &out->vertical_edges);
    }
    clock.Lap(&out->times, Stage::kFeatures);
  } catch (const std::exception& e) {
    // OpenCV throws on inputs it cannot handle; the frame is bad, the run goes on.
    out->bad = true;
    out->message = std::string("feature extraction failed: ") + e.what();
    out->features.Clear(extractor_->options().type);
  }
}

// ---- localizer ----------------------------------------------------------------------

namespace {

MatcherOptions MakeMatcherOptions(const RuntimeProfile& p, int compared_bytes) {
  MatcherOptions o = OptionsFromProfile<MatcherOptions>(p);
  o.descriptor_bytes = compared_bytes;
  o.kernel = MatcherKernelFromName(p.match_kernel);
  return o;
}

const RuntimeProfile& Checked(const RuntimeProfile& p) {
  const std::string why = p.Check();
  if (!why.empty()) throw InputError("profile", why);
  return p;
}

}  // namespace

Localizer::Localizer(const TileReader& tile, const CameraInfo& camera, const RuntimeProfile& profile)
    : tile_(tile),
      profile_(Checked(profile)),
      camera_(camera),
      undistorted_(camera.camera.Undistorted()),
      matcher_(MakeMatcherOptions(profile, ComparedBytes(QueryFeatureTypeForTile(tile)))),
      verifier_(OptionsFromProfile<VerificationOptions>(profile)),
      estimator_(profile.max_matches) {
  const FeatureType type = QueryFeatureTypeForTile(tile);
  descriptor_bits_bytes_ = ComparedBytes(type);
  if (tile.descriptor_bytes() % 8 != 0 || static_cast<int>(tile.descriptor_bytes()) < descriptor_bits_bytes_)
    throw InputError(tile.path(), "descriptor stride " + std::to_string(tile.descriptor_bytes()) +
                                      " bytes is not a multiple of 8 holding " +
                                      std::to_string(DescriptorBytes(type)) + " bytes");
  {
    // Optical axis in the body frame; its yaw is the mounting offset (0 for
    // the default forward-looking camera).
    const Vec3 axis = camera_.body_from_cam.col(2);
    mount_yaw_offset_deg_ = std::hypot(axis.x(), axis.y()) > 1e-6 ? RadToDeg(std::atan2(axis.x(), axis.y())) : 0.0;
  }

  pose_options_ = OptionsFromProfile<AbsolutePoseOptions>(profile_);
  pose_options_.focal_px = 0.5 * (undistorted_.fx + undistorted_.fy);
  pose_options_.minimal_solver = MinimalSolver::kP3P;
  pose_options_.ransac.min_iterations = std::min(10, profile_.max_ransac_iterations);
  pose_options_.body_from_cam = camera_.body_from_cam;
  pose_options_.sigma_px = profile_.pixel_sigma_px > 0 ? profile_.pixel_sigma_px : -1.0;  // <= 0: from the residuals
  std::string why;
  if (!pose_options_.Check(&why)) throw InputError("profile", "pose options: " + why);
  mc_options_ = OptionsFromProfile<MonteCarloCovarianceOptions>(profile_);
  if (profile_.monte_carlo_subsets > 0 && !mc_options_.Check(&why))
    throw InputError("profile", "Monte Carlo options: " + why);

  const size_t num_cutouts = tile.num_cutouts();
  const size_t max_matches = static_cast<size_t>(profile_.max_matches);
  const size_t max_cand = static_cast<size_t>(profile_.max_candidates);
  near_.assign(std::max<size_t>(num_cutouts, 1), 0);
  ranked_.assign(std::max<size_t>(num_cutouts, 1), {0.0, 0});
  candidates_.assign(max_cand, 0);
  spans_.assign(max_cand, DescriptorSpan{});
  span_xy_.assign(max_cand * static_cast<size_t>(profile_.max_db_features_per_cutout) * 2, 0.f);
  matches_.assign(max_matches, DescriptorMatch{});
  point_matches_.assign(max_matches, PointMatch{});
  keep_.assign(max_matches, 0);
  x_norm_.assign(max_matches, Vec2::Zero());
  X_rel_.assign(max_matches, Vec3::Zero());
  scores_.assign(max_matches, 0.f);
  corr_cutout_.assign(max_matches, 0);
  inlier_mask_.assign(max_matches, 0);
  x_rest_.assign(max_matches, Vec2::Zero());
  X_rest_.assign(max_matches, Vec3::Zero());
  scores_rest_.assign(max_matches, 0.f);
  inlier_mask_rest_.assign(max_matches, 0);
  inliers_per_candidate_.assign(max_cand, 0);

  // The global index is usable if its words are of the query's descriptor kind.
  global_index_usable_ = tile.num_words() > 0 && tile.vocabulary_descriptor_type() == tile.descriptor_type() &&
                         static_cast<int>(tile.vocabulary_descriptor_bytes()) >= descriptor_bits_bytes_ &&
                         tile.vocabulary_descriptor_bytes() % 8 == 0 && tile.word_begin().size() == tile.num_words() + 1;
  if (global_index_usable_) {
    word_weight_.assign(tile.num_words(), 0.f);
    touched_words_.assign(static_cast<size_t>(profile_.max_keypoints), 0);
    cutout_score_.assign(num_cutouts, 0.f);
    touched_cutouts_.assign(num_cutouts, 0);
  }
}

Localizer::~Localizer() = default;

void Localizer::PrepareRecord(PoseRecord* record) { record->cutout.reserve(256); }

namespace {
constexpr double kUnknown = std::numeric_limits<double>::quiet_NaN();

// Horizontal yaw (deg, clockwise from grid North) of a direction.
double YawOfDirectionDeg(const Vec3& d) { return RadToDeg(std::atan2(d.x(), d.y())); }
}  // namespace

bool FixCovarianceWithinLimits(const Eigen::Matrix4d& c, double max_position_sigma_m, double max_yaw_sigma_deg) {
  if (!c.allFinite()) return false;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(c.topLeftCorner<3, 3>(), Eigen::EigenvaluesOnly);
  return eig.eigenvalues().maxCoeff() <= max_position_sigma_m * max_position_sigma_m &&
         c(3, 3) <= max_yaw_sigma_deg * max_yaw_sigma_deg;
}

int Localizer::CandidatesNear(double e, double n, double radius_m, double heading_deg, double height_u_m,
                              double height_agl_m) {
  const size_t total = tile_.CutoutsWithin(e, n, radius_m, near_.data(), near_.size());
  const size_t count = std::min(total, near_.size());
  const Vec3 origin = tile_.origin();
  size_t ranked = 0;
  for (size_t i = 0; i < count; ++i) {
    const uint32_t c = near_[i];
    if (tile_.cutout_keypoints(c).empty()) continue;
    double heading_diff = 0;
    if (std::isfinite(heading_deg)) {
      const double cutout_yaw = YawOfDirectionDeg(tile_.cutout(c).world_from_cam.world_from_cam.col(2));
      heading_diff = std::abs(WrapDeg180(cutout_yaw - heading_deg));
      if (heading_diff > profile_.candidate_max_heading_diff_deg) continue;
    }
    const Vec3 p = tile_.cutout_position_rel(c);
    double height_diff = 0;
    if (std::isfinite(height_u_m)) {
      height_diff = p.z() + origin.z() - height_u_m;
    } else if (std::isfinite(height_agl_m)) {
      const double ground_u = tile_.panorama_position_rel(tile_.cutout_panorama(c)).z() + origin.z() -
                              profile_.pano_height_above_ground_m;
      height_diff = p.z() + origin.z() - ground_u - height_agl_m;
    }
    const double de = p.x() + origin.x() - e, dn = p.y() + origin.y() - n;
    const double key = std::sqrt(de * de + dn * dn) + profile_.candidate_heading_weight_m_per_deg * heading_diff +
                       profile_.candidate_height_weight * std::abs(height_diff);
    ranked_[ranked++] = {key, c};
  }
  const size_t keep = std::min(ranked, candidates_.size());
  // Nearest first; ties by cutout index, so the order never depends on the grid.
  std::partial_sort(ranked_.begin(), ranked_.begin() + static_cast<std::ptrdiff_t>(keep),
                    ranked_.begin() + static_cast<std::ptrdiff_t>(ranked));
  for (size_t i = 0; i < keep; ++i) candidates_[i] = ranked_[i].second;
  return static_cast<int>(keep);
}

int Localizer::WordOf(const uint8_t* descriptor) const {
  // Descend the vocabulary tree (schemas/tile.fbs, GlobalIndex): at each
  // level the nearest child of the node chosen on the level above.
  const auto sizes = tile_.vocabulary_level_sizes();
  const uint8_t* centroids = tile_.vocabulary_centroids().data();
  const size_t stride = tile_.vocabulary_descriptor_bytes();
  size_t node = 0;
  for (size_t level = 0; level < sizes.size(); ++level) {
    const size_t branching = level == 0 ? sizes[0] : sizes[level] / std::max<uint32_t>(sizes[level - 1], 1);
    const size_t first = level == 0 ? 0 : node * branching;
    const size_t base = tile_.vocabulary_level_begin(level);
    size_t best = first;
    int best_d = 1 << 30;
    for (size_t j = first; j < first + branching && j < sizes[level]; ++j) {
      const int d = Hamming(descriptor, centroids + (base + j) * stride, descriptor_bits_bytes_);
      if (d < best_d) {
        best_d = d;
        best = j;
      }
    }
    node = best;
  }
  return static_cast<int>(node);
}

int Localizer::CandidatesGlobal(const PreparedFrame& frame, Deadline deadline) {
  if (!global_index_usable_) return 0;
  // tf-idf bag of words, L1 normalised on both sides, scored by the L1
  // similarity sum_w min(q_w, d_w) (Nister and Stewenius, "Scalable
  // recognition with a vocabulary tree", CVPR 2006).
  const auto idf = tile_.word_idf();
  const auto norms = tile_.cutout_norms();
  const int nq = frame.features.size();
  int touched = 0;
  double total = 0;
  for (int i = 0; i < nq; ++i) {
    if ((i & 63) == 0 && deadline.Passed()) break;
    const int w = WordOf(frame.features.descriptor(i));
    const float weight = idf.empty() ? 1.f : idf[static_cast<size_t>(w)];
    if (weight <= 0) continue;
    if (word_weight_[static_cast<size_t>(w)] == 0.f) touched_words_[static_cast<size_t>(touched++)] = static_cast<uint32_t>(w);
    word_weight_[static_cast<size_t>(w)] += weight;
    total += weight;
  }
  int scored = 0;
  for (int k = 0; k < touched; ++k) {
    const uint32_t w = touched_words_[static_cast<size_t>(k)];
    const float q = total > 0 ? static_cast<float>(word_weight_[w] / total) : 0.f;
    word_weight_[w] = 0.f;  // reset for the next frame
    for (const TilePosting& p : tile_.word_postings(w)) {
      if (p.cutout >= cutout_score_.size()) continue;
      const float norm = norms.empty() || norms[p.cutout] <= 0 ? 1.f : norms[p.cutout];
      if (cutout_score_[p.cutout] == 0.f) touched_cutouts_[static_cast<size_t>(scored++)] = p.cutout;
      cutout_score_[p.cutout] += std::min(q, p.weight / norm) + 1e-12f;
    }
  }
  size_t ranked = 0;
  for (int k = 0; k < scored; ++k) {
    const uint32_t c = touched_cutouts_[static_cast<size_t>(k)];
    if (!tile_.cutout_keypoints(c).empty()) ranked_[ranked++] = {-static_cast<double>(cutout_score_[c]), c};
    cutout_score_[c] = 0.f;
  }
  const size_t keep = std::min({ranked, candidates_.size(), static_cast<size_t>(profile_.global_candidates)});
  std::partial_sort(ranked_.begin(), ranked_.begin() + static_cast<std::ptrdiff_t>(keep),
                    ranked_.begin() + static_cast<std::ptrdiff_t>(ranked));
  for (size_t i = 0; i < keep; ++i) candidates_[i] = ranked_[i].second;
  return static_cast<int>(keep);
}

int Localizer::SelectCandidates(const PreparedFrame& frame, Deadline deadline) {
  // 1. The last pose, if recent.
  if (has_prior_ && std::abs(frame.t_s - prior_t_s_) <= profile_.prior_max_age_s) {
    const int n = CandidatesNear(prior_position_.x(), prior_position_.y(), profile_.candidate_radius_m,
                                 prior_heading_deg_, prior_position_.z(), kUnknown);
    if (n > 0) {
      info_.prior = PriorKind::kLastPose;
      return n;
    }
  }
  // 2. The frame's GPS fix; one outside the tile leaves nothing to match.
  if (gps_fix_ == GpsFix::kOutsideTile) {
    info_.prior = PriorKind::kGpsOutsideTile;
    return 0;
  }
  if (gps_fix_ == GpsFix::kInTile) {
    const Vec3& w = gps_world_;
    const double heading = frame.mag_yaw_deg ? WrapDeg180(*frame.mag_yaw_deg + mount_yaw_offset_deg_)
                                             : std::numeric_limits<double>::quiet_NaN();
    // GPS heights are off by 10 m and more in urban canyons: the sonar's
    // height above ground, if any, ranks the candidates instead.
    const double agl = frame.agl_m.value_or(kUnknown);
    int n = CandidatesNear(w.x(), w.y(), profile_.candidate_radius_m, heading, kUnknown, agl);
    // A wrong magnetometer must not leave the frame without candidates.
    if (n == 0 && std::isfinite(heading))
      n = CandidatesNear(w.x(), w.y(), profile_.candidate_radius_m, kUnknown, kUnknown, agl);
    if (n > 0) {
      info_.prior = PriorKind::kGps;
      return n;
    }
  }
  // 3. No prior: the whole tile through the global index.
  const int n = CandidatesGlobal(frame, deadline);
  if (n > 0) info_.prior = PriorKind::kGlobal;
  return n;
}

void Localizer::Solve(const PreparedFrame& frame, PoseRecord* out, StageTimes* times) {
  BeginFrame(frame, out);
  if (frame.bad) return Finish(frame, PoseStatus::kBadFrame, out);
  const Deadline deadline = frame.deadline;
  if (frame.over_budget || deadline.Passed()) {
    info_.deadline_hit = true;
    return Finish(frame, PoseStatus::kOverBudget, out);
  }
  StageClock clock;
  uint64_t rng = FrameSeed(profile_.seed, frame.frame_id);

  const int num_candidates = SelectCandidates(frame, deadline);
  info_.candidates = num_candidates;
  clock.Lap(times, Stage::kCandidates);
  if (num_candidates == 0)
    return Finish(frame, deadline.Passed() ? PoseStatus::kOverBudget : PoseStatus::kNoCandidates, out);

  const int num_matches = MatchCandidates(frame, num_candidates, deadline);
  info_.matches = num_matches;
  clock.Lap(times, Stage::kMatch);
  if (num_matches == 0) return Finish(frame, OverBudgetOr(PoseStatus::kNoMatch), out);

  const int best_group = VerifyCandidates(frame, num_matches, deadline);
  clock.Lap(times, Stage::kVerify);

  const int n = CollectCorrespondences(frame, num_matches, best_group);
  info_.verified = n;
  if (n == 0) return Finish(frame, OverBudgetOr(PoseStatus::kNoMatch), out);
  if (n < profile_.min_inliers) return Finish(frame, OverBudgetOr(PoseStatus::kTooFewInliers), out);

  const AbsolutePoseResult pr = estimator_.Estimate(x_norm_.data(), X_rel_.data(), n, scores_.data(), pose_options_,
                                                    deadline.at, rng, inlier_mask_.data());
  info_.termination = pr.termination;
  info_.inliers = pr.num_inliers;
  if (pr.termination == RansacTermination::kDeadline) info_.deadline_hit = true;
  clock.Lap(times, Stage::kPose);
  if (!pr.success) return Finish(frame, OverBudgetOr(PoseStatus::kTooFewInliers), out);
  if (pr.num_inliers < profile_.min_inliers) return Finish(frame, PoseStatus::kTooFewInliers, out);
  Pose pose = pr.world_from_cam;
  pose.position += tile_.origin();
  const uint32_t matched_cutout = MostSupportedCandidate(n, num_candidates);

  Eigen::Matrix4d covariance;
  const bool have_covariance = EstimateCovariance(pr, deadline, rng, &covariance);
  CheckAmbiguity(n, pr.num_inliers, pose, deadline, rng);
  clock.Lap(times, Stage::kCovariance);

  out->inliers = pr.num_inliers;
  const TileCutoutView cutout = tile_.cutout(matched_cutout);
  out->cutout.assign(cutout.id.data(), cutout.id.size());  // within the reserved capacity: no allocation
  Vec3 lat_lon_h = Vec3::Zero();
  const PoseStatus status = Plausibility(frame, pose, cutout, n, have_covariance, covariance, &lat_lon_h);
  if (status == PoseStatus::kOk) {
    out->has_pose = true;
    out->source = PoseSource::kGlobal;
    out->world_from_cam = pose;
    out->lat_deg = lat_lon_h.x();
    out->lon_deg = lat_lon_h.y();
    out->yaw_deg = BodyYawDeg(pose.world_from_cam, camera_.body_from_cam);
    out->covariance = covariance;
    SetPrior(pose, frame.t_s);
  }
  clock.Lap(times, Stage::kOutput);
  Finish(frame, status, out);
}

void Localizer::BeginFrame(const PreparedFrame& frame, PoseRecord* out) {
  info_ = SolveInfo{};
  gps_fix_ = GpsFixInWorld(tile_.geo_transform(), frame, &gps_world_);
  out->frame_id = frame.frame_id;
  out->t_s = frame.t_s;
  out->status = PoseStatus::kNoMatch;
  out->source = PoseSource::kNone;
  out->has_pose = false;
  out->world_from_cam = Pose{};
  out->lat_deg = out->lon_deg = out->yaw_deg = 0;
  out->covariance.setZero();
  out->inliers = 0;
  out->cutout.clear();
}

void Localizer::Finish(const PreparedFrame& frame, PoseStatus status, PoseRecord* out) {
  out->status = status;
  // A frame that used the last pose as its prior and found no pose drops
  // that prior: the drone may have moved away from it (or it was wrong),
  // and the next frame starts again from its GPS fix or the global index.
  if (status != PoseStatus::kOk && info_.prior == PriorKind::kLastPose) has_prior_ = false;
  out->ms = frame.times[Stage::kCapture] + MsBetween(frame.captured, SteadyClock::now());
}

PoseStatus Localizer::OverBudgetOr(PoseStatus status) const {
  return info_.deadline_hit ? PoseStatus::kOverBudget : status;
}

int Localizer::MatchCandidates(const PreparedFrame& frame, int num_candidates, Deadline deadline) {
  const int max_db = profile_.max_db_features_per_cutout;
  for (int k = 0; k < num_candidates; ++k) {
    const uint32_t c = candidates_[static_cast<size_t>(k)];
    const auto kps = tile_.cutout_keypoints(c);
    // A cutout with more features than the capacity is matched on its first
    // max_db_features_per_cutout (the builder stores the strongest first).
    const int count = static_cast<int>(std::min<size_t>(kps.size(), static_cast<size_t>(max_db)));
    float* xy = span_xy_.data() + static_cast<size_t>(k) * static_cast<size_t>(max_db) * 2;
    for (int i = 0; i < count; ++i) {
      xy[2 * i] = kps[static_cast<size_t>(i)].x;
      xy[2 * i + 1] = kps[static_cast<size_t>(i)].y;
    }
    DescriptorSpan& s = spans_[static_cast<size_t>(k)];
    s.data = tile_.cutout_descriptors(c).data();
    s.count = count;
    s.stride_bytes = static_cast<int>(tile_.descriptor_bytes());
    s.xy = xy;
  }
  const MatchReport mr = matcher_.Match(frame.features.descriptors(), frame.features.size(), kDescriptorStrideBytes,
                                        spans_.data(), num_candidates, matches_.data(),
                                        static_cast<int>(matches_.size()), deadline.at);
  if (mr.status == MatchStatus::kOverBudget) info_.deadline_hit = true;
  return mr.matches;
}

int Localizer::VerifyCandidates(const PreparedFrame& frame, int num_matches, Deadline deadline) {
  // The matches come grouped by candidate; each group is verified alone and
  // kept whole or dropped whole (keep_).
  const Keypoint* qk = frame.features.keypoints();
  const bool verify = profile_.verify_neighbourhood || profile_.verify_homography;
  int best_group = -1, best_group_kept = 0;
  for (int begin = 0; begin < num_matches;) {
    const int group = matches_[static_cast<size_t>(begin)].cutout;
    int end = begin;
    while (end < num_matches && matches_[static_cast<size_t>(end)].cutout == group) ++end;
    const int count = end - begin;
    const float* xy = spans_[static_cast<size_t>(group)].xy;
    int kept = 0;
    if (!verify) {
      kept = count;
    } else if (!info_.deadline_hit) {
      for (int i = 0; i < count; ++i) {
        const DescriptorMatch& m = matches_[static_cast<size_t>(begin + i)];
        PointMatch& p = point_matches_[static_cast<size_t>(i)];
        p.xa = qk[m.query].x;
        p.ya = qk[m.query].y;
        p.xb = xy[2 * m.db];
        p.yb = xy[2 * m.db + 1];
      }
      const VerifyReport vr = verifier_.Verify(point_matches_.data(), count, keep_.data() + begin, deadline.at);
      if (vr.status == VerifyStatus::kOverBudget) info_.deadline_hit = true;
      if (vr.status == VerifyStatus::kOk && vr.kept >= profile_.verify_min_matches) kept = vr.kept;
    }
    // Unverified, a group is kept whole; verified, it keeps the verifier's
    // flags if accepted and is dropped whole if not.
    if (!verify) std::fill(keep_.begin() + begin, keep_.begin() + end, uint8_t{1});
    else if (kept == 0) std::fill(keep_.begin() + begin, keep_.begin() + end, uint8_t{0});
    if (kept > best_group_kept) {
      best_group_kept = kept;
      best_group = group;
    }
    begin = end;
  }
  return best_group;
}

int Localizer::CollectCorrespondences(const PreparedFrame& frame, int num_matches, int best_group) {
  const Keypoint* qk = frame.features.keypoints();
  const auto points = tile_.points3d();
  int n = 0;
  for (int i = 0; i < num_matches; ++i) {
    if (!keep_[static_cast<size_t>(i)]) continue;
    const DescriptorMatch& m = matches_[static_cast<size_t>(i)];
    if (!profile_.pool_candidates && m.cutout != best_group) continue;
    const size_t feature = tile_.cutout_keypoints(candidates_[static_cast<size_t>(m.cutout)]).data() -
                           tile_.keypoints().data() + static_cast<size_t>(m.db);
    const TilePoint3f& P = points[feature];
    const Vec3 X(P.x, P.y, P.z);
    if (!X.allFinite()) continue;
    const Keypoint& kp = qk[m.query];
    x_norm_[static_cast<size_t>(n)] =
        Vec2((kp.x - undistorted_.cx) / undistorted_.fx, (kp.y - undistorted_.cy) / undistorted_.fy);
    X_rel_[static_cast<size_t>(n)] = X;
    scores_[static_cast<size_t>(n)] = -static_cast<float>(m.distance);
    corr_cutout_[static_cast<size_t>(n)] = m.cutout;
    ++n;
  }
  return n;
}

uint32_t Localizer::MostSupportedCandidate(int n, int num_candidates) {
  std::fill(inliers_per_candidate_.begin(), inliers_per_candidate_.end(), 0);
  for (int i = 0; i < n; ++i)
    if (inlier_mask_[static_cast<size_t>(i)]) ++inliers_per_candidate_[static_cast<size_t>(corr_cutout_[static_cast<size_t>(i)])];
  int best = 0;
  for (int k = 1; k < num_candidates; ++k)
    if (inliers_per_candidate_[static_cast<size_t>(k)] > inliers_per_candidate_[static_cast<size_t>(best)]) best = k;
  return candidates_[static_cast<size_t>(best)];
}

bool Localizer::EstimateCovariance(const AbsolutePoseResult& pr, Deadline deadline, uint64_t& rng,
                                   Eigen::Matrix4d* covariance) {
  info_.analytic_valid = pr.covariance_valid && pr.enu_yaw_covariance.allFinite();
  Eigen::Matrix4d& cov = *covariance;
  cov = pr.enu_yaw_covariance;
  bool have_cov = info_.analytic_valid;
  if (profile_.covariance != "analytic" && profile_.monte_carlo_subsets > 0 && !deadline.Passed()) {
    const EnuYawCovariance mc = estimator_.MonteCarloCovariance(mc_options_, deadline.at, rng);
    if (mc.deadline_hit) info_.deadline_hit = true;
    info_.monte_carlo_valid = mc.valid && mc.covariance.allFinite();
    if (info_.monte_carlo_valid) {
      const bool take_mc = profile_.covariance == "monte_carlo" || !have_cov ||
                           mc.covariance.topLeftCorner<3, 3>().trace() > cov.topLeftCorner<3, 3>().trace();
      if (take_mc) {
        cov = mc.covariance;
        have_cov = true;
        info_.reported_monte_carlo = true;
      }
    }
  }
  cov *= profile_.covariance_scale;
  if (have_cov) {
    cov.topLeftCorner<3, 3>().diagonal().array() += profile_.model_position_sigma_m * profile_.model_position_sigma_m;
    cov(3, 3) += profile_.model_yaw_sigma_deg * profile_.model_yaw_sigma_deg;
  }
  return have_cov;
}

void Localizer::CheckAmbiguity(int n, int num_inliers, const Pose& pose, Deadline deadline, uint64_t& rng) {
  // A window grid supports the true pose and poses shifted by whole window
  // or floor periods, each with its own consistent subset of the matches.
  // RANSAC once more on the first pose's outliers: a second pose with a
  // comparable support, elsewhere, means the frame cannot tell them apart.
  // (After the covariance: the estimator's Monte Carlo uses the first problem.)
  if (profile_.ambiguity_inlier_ratio <= 0 || deadline.Passed()) return;
  int rest = 0;
  for (int i = 0; i < n; ++i) {
    if (inlier_mask_[static_cast<size_t>(i)]) continue;
    x_rest_[static_cast<size_t>(rest)] = x_norm_[static_cast<size_t>(i)];
    X_rest_[static_cast<size_t>(rest)] = X_rel_[static_cast<size_t>(i)];
    scores_rest_[static_cast<size_t>(rest)] = scores_[static_cast<size_t>(i)];
    ++rest;
  }
  const int needed =
      std::max(profile_.min_inliers, static_cast<int>(std::ceil(profile_.ambiguity_inlier_ratio * num_inliers)));
  if (rest < needed) return;
  const AbsolutePoseResult second = estimator_.Estimate(x_rest_.data(), X_rest_.data(), rest, scores_rest_.data(),
                                                        pose_options_, deadline.at, rng, inlier_mask_rest_.data());
  if (!second.success) return;
  info_.second_inliers = second.num_inliers;
  info_.second_separation_m = (second.world_from_cam.position + tile_.origin() - pose.position).norm();
  info_.ambiguous = second.num_inliers >= needed && info_.second_separation_m > profile_.ambiguity_min_separation_m;
}

bool Localizer::SeesInliersFromBehind(const Pose& pose, const Vec3& cutout_camera, int n) const {
  // The tile has no footprints, so "inside a building" is judged from the
  // inlier points, which lie on surfaces the cutout's camera sees. A fix
  // that sees most of them from the opposite side (horizontal viewing
  // directions more than 135 deg apart) is behind those facades, i.e.
  // inside the block.
  int behind = 0, counted = 0;
  const Vec3 origin = tile_.origin();
  const Vec3 cam_rel = pose.position - origin, cut_rel = cutout_camera - origin;
  for (int i = 0; i < n; ++i) {
    if (!inlier_mask_[static_cast<size_t>(i)]) continue;
    const Vec3& X = X_rel_[static_cast<size_t>(i)];
    const Vec2 a(cam_rel.x() - X.x(), cam_rel.y() - X.y());
    const Vec2 b(cut_rel.x() - X.x(), cut_rel.y() - X.y());
    const double na = a.norm(), nb = b.norm();
    if (na < 1e-6 || nb < 1e-6) continue;
    ++counted;
    if (a.dot(b) < -0.70710678 * na * nb) ++behind;
  }
  return counted > 0 && 2 * behind > counted;
}

PoseStatus Localizer::Plausibility(const PreparedFrame& frame, const Pose& pose, const TileCutoutView& cutout, int n,
                                   bool have_covariance, const Eigen::Matrix4d& covariance, Vec3* lat_lon_h) {
  const Vec3 cutout_camera = cutout.world_from_cam.position;
  info_.distance_to_cutout_m = (pose.position - cutout_camera).norm();
  if (!pose.position.allFinite() || !pose.world_from_cam.allFinite() ||
      info_.distance_to_cutout_m > profile_.max_distance_to_cutout_m)
    return PoseStatus::kImplausible;
  const double ground_u = tile_.panorama(cutout.panorama).world_from_pano.position.z() -
                          profile_.pano_height_above_ground_m;
  const double height = pose.position.z() - ground_u;
  if (height < profile_.min_height_above_ground_m || height > profile_.max_height_above_ground_m)
    return PoseStatus::kImplausible;
  if (SeesInliersFromBehind(pose, cutout_camera, n)) return PoseStatus::kImplausible;
  if (profile_.max_distance_to_gps_m > 0 && gps_fix_ == GpsFix::kInTile &&
      std::hypot(pose.position.x() - gps_world_.x(), pose.position.y() - gps_world_.y()) > profile_.max_distance_to_gps_m)
    return PoseStatus::kImplausible;
  if (frame.agl_m && std::abs(height - *frame.agl_m) > profile_.max_sonar_height_diff_m) return PoseStatus::kImplausible;
  if (frame.mag_yaw_deg && profile_.max_mag_yaw_diff_deg < 180) {
    const double yaw = BodyYawDeg(pose.world_from_cam, camera_.body_from_cam);
    if (std::abs(WrapDeg180(yaw - *frame.mag_yaw_deg)) > profile_.max_mag_yaw_diff_deg) return PoseStatus::kImplausible;
  }
  if (info_.ambiguous || !have_covariance ||
      !FixCovarianceWithinLimits(covariance, profile_.max_position_sigma_m, profile_.max_yaw_sigma_deg))
    return PoseStatus::kUncertain;
  // A pose outside the tile's extent has no lat/lon: the tile cannot vouch for it.
  if (!tile_.geo_transform().Wgs84FromWorld(pose.position, lat_lon_h)) return PoseStatus::kImplausible;
  return PoseStatus::kOk;
}

void Localizer::SetPrior(const Pose& pose, double t_s) {
  if (!pose.position.allFinite() || !pose.world_from_cam.allFinite()) return;
  has_prior_ = true;
  prior_position_ = pose.position;
  prior_t_s_ = t_s;
  prior_heading_deg_ = YawOfDirectionDeg(pose.world_from_cam.col(2));
}

}  // namespace mavloc
