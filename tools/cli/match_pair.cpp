#include "tools/cli/match_pair.h"

#include <ctime>
#include <stdexcept>

namespace mavloc {

double ThreadCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

PairMatchResult MatchImagePair(const cv::Mat& a, const cv::Mat& b, const PairMatchOptions& options) {
  if (a.empty() || b.empty()) throw std::invalid_argument("MatchImagePair: empty image");
  PairMatchResult result;

  double t0 = ThreadCpuMs();
  FeatureExtractor extractor(options.features, a.cols, a.rows);
  FeatureSet query(options.features.max_keypoints);
  extractor.Extract(a, cv::Mat(), &query);
  result.query_features = query.size();
  result.query_features_ms = ThreadCpuMs() - t0;

  t0 = ThreadCpuMs();
  std::vector<SimulatedView> views;
  int per_view = options.features.max_keypoints;
  if (options.simulate_views) {
    views = PlanAffineViews(b.cols, b.rows, options.views);
    per_view = options.views.max_keypoints_per_view;
  } else {
    SimulatedView v;
    v.width = b.cols;
    v.height = b.rows;
    views.push_back(v);
  }
  FeatureSet database(per_view * static_cast<int>(views.size()));
  SimulateAndExtract(b, cv::Mat(), views, per_view, options.features, &database);
  result.database_features = database.size();
  result.views = static_cast<int>(views.size());
  result.database_features_ms = ThreadCpuMs() - t0;

  t0 = ThreadCpuMs();
  std::vector<float> xy(2 * static_cast<size_t>(database.size()));
  for (int i = 0; i < database.size(); ++i) {
    xy[2 * static_cast<size_t>(i)] = database.keypoints()[i].x;
    xy[2 * static_cast<size_t>(i) + 1] = database.keypoints()[i].y;
  }
  MatcherOptions mo = options.matcher;
  mo.descriptor_bytes = DescriptorBytes(options.features.type) <= 32 ? 32 : 64;
  mo.max_query = std::max(1, query.size());
  mo.max_db_per_cutout = std::max(1, database.size());
  Matcher matcher(mo);
  DescriptorSpan span;
  span.data = database.descriptors();
  span.count = database.size();
  span.stride_bytes = kDescriptorStrideBytes;
  span.xy = xy.data();
  std::vector<DescriptorMatch> matches(static_cast<size_t>(std::max(1, query.size())));
  const MatchReport report = matcher.Match(query.descriptors(), query.size(), kDescriptorStrideBytes, &span, 1,
                                           matches.data(), static_cast<int>(matches.size()));
  result.match_ms = ThreadCpuMs() - t0;

  std::vector<PointMatch> points;
  points.reserve(static_cast<size_t>(report.matches));
  for (int i = 0; i < report.matches; ++i) {
    const DescriptorMatch& m = matches[static_cast<size_t>(i)];
    const Keypoint& ka = query.keypoints()[m.query];
    const Keypoint& kb = database.keypoints()[m.db];
    PairMatch pm;
    pm.xa = ka.x; pm.ya = ka.y; pm.xb = kb.x; pm.yb = kb.y;
    pm.score = m.second_distance > 0 ? 1.0f - static_cast<float>(m.distance) / static_cast<float>(m.second_distance) : 1.0f;
    pm.view_id = kb.view_id;
    result.raw.push_back(pm);
    points.push_back(PointMatch{ka.x, ka.y, kb.x, kb.y});
  }

  if (!options.verify) {
    result.verified = result.raw;
    return result;
  }
  t0 = ThreadCpuMs();
  VerificationOptions vo = options.verification;
  vo.max_matches = std::max(1, static_cast<int>(points.size()));
  Verifier verifier(vo);
  std::vector<uint8_t> keep(points.size());
  result.verify_report = verifier.Verify(points.data(), static_cast<int>(points.size()), keep.data());
  for (size_t i = 0; i < points.size(); ++i)
    if (keep[i]) result.verified.push_back(result.raw[i]);
  result.verify_ms = ThreadCpuMs() - t0;
  return result;
}

}  // namespace mavloc
