#include "builder/view_simulation.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/LU>
#include <opencv2/imgproc.hpp>

namespace mavloc {

namespace {

constexpr double kPiLocal = 3.14159265358979323846;

Eigen::Vector2d Apply(const Eigen::Matrix3d& h, double x, double y) {
  const Eigen::Vector3d p = h * Eigen::Vector3d(x, y, 1.0);
  return p.head<2>() / p.z();
}

cv::Mat ToCv(const Eigen::Matrix3d& h) {
  cv::Mat m(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m.at<double>(r, c) = h(r, c);
  return m;
}

// Rotation by phi about the image, translated so the rotated image's bounding
// box starts at (0, 0); writes the box size.
Eigen::Matrix3d RotationIntoBox(int width, int height, double phi_deg, int* box_w, int* box_h) {
  const double a = phi_deg * kPiLocal / 180.0;
  Eigen::Matrix3d r;
  r << std::cos(a), std::sin(a), 0, -std::sin(a), std::cos(a), 0, 0, 0, 1;
  double min_x = 1e300, min_y = 1e300, max_x = -1e300, max_y = -1e300;
  const double cx[4] = {-0.5, width - 0.5, -0.5, width - 0.5};
  const double cy[4] = {-0.5, -0.5, height - 0.5, height - 0.5};
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector2d p = Apply(r, cx[i], cy[i]);
    min_x = std::min(min_x, p.x()); max_x = std::max(max_x, p.x());
    min_y = std::min(min_y, p.y()); max_y = std::max(max_y, p.y());
  }
  Eigen::Matrix3d t = Eigen::Matrix3d::Identity();
  t(0, 2) = -min_x - 0.5;
  t(1, 2) = -min_y - 0.5;
  *box_w = static_cast<int>(std::ceil(max_x - min_x));
  *box_h = static_cast<int>(std::ceil(max_y - min_y));
  return t * r;
}

}  // namespace

std::string ViewSimulationOptions::Check() const {
  for (double t : tilts)
    if (!(t > 1.0 && t <= 8.0)) return "every tilt must be in (1, 8]";
  if (!(longitude_step_deg > 0 && longitude_step_deg <= 180)) return "longitude_step_deg must be in (0, 180]";
  if (max_keypoints_per_view < 1) return "max_keypoints_per_view must be >= 1";
  if (!include_original && tilts.empty()) return "no views: include_original is off and tilts is empty";
  return "";
}

std::vector<SimulatedView> PlanAffineViews(int width, int height, const ViewSimulationOptions& options) {
  std::string why = options.Check();
  if (!why.empty()) throw std::invalid_argument("ViewSimulationOptions: " + why);
  std::vector<SimulatedView> views;
  int id = 0;
  if (options.include_original) {
    SimulatedView v;
    v.view_id = id++;
    v.width = width;
    v.height = height;
    views.push_back(v);
  }
  for (double t : options.tilts) {
    const double step = options.longitude_step_deg / t;
    for (double phi = 0; phi < 180.0 - 1e-9; phi += step) {
      int bw = 0, bh = 0;
      const Eigen::Matrix3d rot = RotationIntoBox(width, height, phi, &bw, &bh);
      // cv::resize pixel centres: u = (x + 0.5) / t - 0.5.
      Eigen::Matrix3d squeeze = Eigen::Matrix3d::Identity();
      squeeze(0, 0) = 1.0 / t;
      squeeze(0, 2) = 0.5 / t - 0.5;
      SimulatedView v;
      v.view_id = id++;
      v.tilt = t;
      v.longitude_deg = phi;
      v.sim_from_cutout = squeeze * rot;
      v.width = std::max(1, static_cast<int>(std::lround(bw / t)));
      v.height = bh;
      views.push_back(v);
    }
  }
  return views;
}

void RenderView(const cv::Mat& cutout, const cv::Mat& valid_mask, const SimulatedView& view,
                cv::Mat* image, cv::Mat* mask) {
  cv::Mat ones(cutout.size(), CV_8U, cv::Scalar(255));
  if (!valid_mask.empty()) ones.setTo(0, valid_mask == 0);
  if (view.tilt == 1.0 && view.sim_from_cutout.isIdentity(0.0)) {
    *image = cutout;
    *mask = ones;
    return;
  }
  if (view.tilt > 1.0) {
    // ASIFT: rotate, blur along x, subsample x.
    Eigen::Matrix3d squeeze_inv = Eigen::Matrix3d::Identity();
    squeeze_inv(0, 0) = view.tilt;
    squeeze_inv(0, 2) = 0.5 * view.tilt - 0.5;
    const Eigen::Matrix3d rot = squeeze_inv * view.sim_from_cutout;
    const int bw = static_cast<int>(std::lround(view.width * view.tilt));
    cv::Mat rot_cv = ToCv(rot)(cv::Rect(0, 0, 3, 2));
    cv::Mat rotated, rotated_mask;
    cv::warpAffine(cutout, rotated, rot_cv, cv::Size(bw, view.height), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    cv::warpAffine(ones, rotated_mask, rot_cv, cv::Size(bw, view.height), cv::INTER_NEAREST, cv::BORDER_CONSTANT);
    const double sigma = 0.8 * std::sqrt(view.tilt * view.tilt - 1.0);
    const int half = std::max(1, static_cast<int>(std::ceil(3.0 * sigma)));
    cv::Mat kx = cv::getGaussianKernel(2 * half + 1, sigma, CV_32F);
    cv::Mat ky = (cv::Mat_<float>(1, 1) << 1.0f);
    cv::Mat blurred;
    cv::sepFilter2D(rotated, blurred, -1, kx, ky, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
    cv::resize(blurred, *image, cv::Size(view.width, view.height), 0, 0, cv::INTER_LINEAR);
    cv::resize(rotated_mask, *mask, cv::Size(view.width, view.height), 0, 0, cv::INTER_NEAREST);
  } else {
    cv::Mat src = cutout;
    if (view.blur_sigma_px > 0) cv::GaussianBlur(cutout, src, cv::Size(0, 0), view.blur_sigma_px);
    cv::warpPerspective(src, *image, ToCv(view.sim_from_cutout), cv::Size(view.width, view.height),
                        cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    cv::warpPerspective(ones, *mask, ToCv(view.sim_from_cutout), cv::Size(view.width, view.height),
                        cv::INTER_NEAREST, cv::BORDER_CONSTANT);
  }
  // Keep detections away from the black border the warp leaves.
  cv::erode(*mask, *mask, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(7, 7)));
}

int SimulateAndExtract(const cv::Mat& cutout, const cv::Mat& valid_mask,
                       const std::vector<SimulatedView>& views, int max_keypoints_per_view,
                       const FeatureOptions& feature_options, FeatureSet* out) {
  if (cutout.empty()) throw std::invalid_argument("SimulateAndExtract: empty cutout image");
  if (!valid_mask.empty() && (valid_mask.size() != cutout.size() || valid_mask.type() != CV_8U))
    throw std::invalid_argument("SimulateAndExtract: valid_mask must be 8-bit and of the cutout's size");
  FeatureOptions fo = feature_options;
  fo.max_keypoints = max_keypoints_per_view;
  FeatureExtractor extractor(fo, cutout.cols, cutout.rows);
  if (out->size() == 0) out->Clear(fo.type);
  const int before = out->size();
  cv::Mat image, mask;
  FeatureSet view_features(fo.max_keypoints);
  for (const SimulatedView& view : views) {
    RenderView(cutout, valid_mask, view, &image, &mask);
    cv::Matx33d sim_from_cutout;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) sim_from_cutout(r, c) = view.sim_from_cutout(r, c);
    extractor.Extract(image, mask, &view_features, &sim_from_cutout);
    const Eigen::Matrix3d cutout_from_sim = view.sim_from_cutout.inverse();
    for (int i = 0; i < view_features.size(); ++i) {
      const Keypoint& k = view_features.keypoints()[i];
      const Eigen::Vector2d p = Apply(cutout_from_sim, k.x, k.y);
      const int px = static_cast<int>(std::lround(p.x())), py = static_cast<int>(std::lround(p.y()));
      if (px < 0 || py < 0 || px >= cutout.cols || py >= cutout.rows) continue;
      if (!valid_mask.empty() && valid_mask.at<uint8_t>(py, px) == 0) continue;
      // Local area change of the back-mapping, by finite differences.
      const Eigen::Vector2d px1 = Apply(cutout_from_sim, k.x + 1.0, k.y) - p;
      const Eigen::Vector2d py1 = Apply(cutout_from_sim, k.x, k.y + 1.0) - p;
      const double area = std::abs(px1.x() * py1.y() - px1.y() * py1.x());
      Keypoint kp = k;
      kp.x = static_cast<float>(p.x());
      kp.y = static_cast<float>(p.y());
      kp.size_px = static_cast<float>(k.size_px * std::sqrt(area));
      kp.view_id = static_cast<int16_t>(view.view_id);
      if (!out->Push(kp, view_features.descriptor(i), DescriptorBytes(fo.type))) return out->size() - before;
    }
  }
  return out->size() - before;
}

}  // namespace mavloc
