#include "runtime/vertical.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include <Eigen/Eigenvalues>

#include "common/features/image_ops.h"

namespace mavloc {

namespace {
size_t CellCount(int width, int height, int cell_px) {
  const int c = std::max(cell_px, 1);
  return static_cast<size_t>(((width + c - 1) / c) * ((height + c - 1) / c));
}
}  // namespace

void EdgeSamples::Reserve(int width, int height, int cell_px) {
  samples.assign(CellCount(width, height, cell_px), EdgeSample{});
  count = 0;
}

size_t VerticalEdgeSampler::capacity() const { return CellCount(gx_.cols, gx_.rows, options_.cell_px); }

VerticalEdgeSampler::VerticalEdgeSampler(int width, int height, const VerticalOptions& options)
    : options_(options), gx_(height, width, CV_16S), gy_(height, width, CV_16S) {}

void VerticalEdgeSampler::Sample(const cv::Mat& gray, const cv::Mat& mask, EdgeSamples* out) {
  out->Clear();
  if (gray.empty() || gray.type() != CV_8UC1 || gray.size() != gx_.size()) return;
  const bool masked = !mask.empty() && mask.size() == gray.size() && mask.type() == CV_8UC1;
  ScharrGradients(gray, &gx_, &gy_);  // into the images allocated at construction
  // A vertical image line has a horizontal gradient: |gy| <= tan(max) |gx|.
  const float tan_max = static_cast<float>(std::tan(DegToRad(options_.max_line_tilt_deg)));
  const int min_mag2 = static_cast<int>(options_.min_gradient * options_.min_gradient);
  const int cell = std::max(options_.cell_px, 1);
  const int w = gray.cols, h = gray.rows;
  const int capacity = static_cast<int>(out->samples.size());
  for (int y0 = 1; y0 < h - 1; y0 += cell) {
    for (int x0 = 1; x0 < w - 1; x0 += cell) {
      // The cell's edge pixels summed into a structure tensor: its main
      // axis is the edge normal, averaged over the pixels of the edge (one
      // pixel's gradient direction is off by degrees), at their centroid.
      double sxx = 0, sxy = 0, syy = 0, sx = 0, sy = 0;
      int n = 0;
      const int y1 = std::min(y0 + cell, h - 1), x1 = std::min(x0 + cell, w - 1);
      for (int y = y0; y < y1; ++y) {
        const int16_t* gx = gx_.ptr<int16_t>(y);
        const int16_t* gy = gy_.ptr<int16_t>(y);
        const uint8_t* m = masked ? mask.ptr<uint8_t>(y) : nullptr;
        for (int x = x0; x < x1; ++x) {
          if (m != nullptr && m[x] == 0) continue;
          const int a = gx[x], b = gy[x];
          if (static_cast<float>(std::abs(b)) > tan_max * static_cast<float>(std::abs(a))) continue;
          const int mag2 = a * a + b * b;
          if (mag2 < min_mag2) continue;
          sxx += static_cast<double>(a) * a;
          sxy += static_cast<double>(a) * b;
          syy += static_cast<double>(b) * b;
          sx += static_cast<double>(mag2) * x;
          sy += static_cast<double>(mag2) * y;
          ++n;
        }
      }
      if (n < options_.min_cell_pixels || out->count >= capacity) continue;
      const double trace = sxx + syy;
      const double diff = std::sqrt((sxx - syy) * (sxx - syy) + 4 * sxy * sxy);
      const double l1 = 0.5 * (trace + diff), l2 = 0.5 * (trace - diff);
      if (!(l1 > 0) || (l1 - l2) < options_.min_coherence * (l1 + l2)) continue;  // a corner or texture
      // Main eigenvector of [sxx sxy; sxy syy].
      double ex = sxy, ey = l1 - sxx;
      if (std::abs(ex) + std::abs(ey) < 1e-12 * l1) {
        ex = sxx >= syy ? 1 : 0;
        ey = sxx >= syy ? 0 : 1;
      }
      const double en = std::sqrt(ex * ex + ey * ey);
      EdgeSample& s = out->samples[static_cast<size_t>(out->count++)];
      s.x = static_cast<float>(sx / trace);
      s.y = static_cast<float>(sy / trace);
      s.gx = static_cast<float>(ex / en);
      s.gy = static_cast<float>(ey / en);
    }
  }
}

namespace {

// The edge line through the sample (normal to its gradient) in normalised
// image coordinates, unit norm: a pixel line l_px has l_px . K p = 0 for
// the normalised p, so the normalised line is K^T l_px.
Vec3 NormalisedLine(const EdgeSample& e, const PinholeCamera& c) {
  const double gx = e.gx, gy = e.gy;
  const double l3 = -(gx * e.x + gy * e.y);
  const Vec3 l(c.fx * gx, c.fy * gy, c.cx * gx + c.cy * gy + l3);
  const double n = l.norm();
  return n > 0 ? Vec3(l / n) : Vec3::Zero();
}

// Two unit vectors spanning the plane normal to u.
void TangentBasis(const Vec3& u, Vec3* a, Vec3* b) {
  const Vec3 helper = std::abs(u.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
  *a = u.cross(helper).normalized();
  *b = u.cross(*a);
}

}  // namespace

VerticalEstimate VerticalEstimator::Estimate(const EdgeSamples& samples, const PinholeCamera& camera,
                                             const Vec3& predicted_up_in_cam, double gate_rad) const {
  VerticalEstimate est;
  if (!(predicted_up_in_cam.norm() > 0) || !(camera.fx > 0) || !(camera.fy > 0)) return est;
  const Vec3 predicted = predicted_up_in_cam.normalized();
  const double s = DegToRad(options_.residual_sigma_deg);
  const double gate = std::clamp(gate_rad, 3.0 * s, DegToRad(30.0));
  const double sin_gate = std::sin(gate);
  Vec3 u = predicted;
  Mat3 M = Mat3::Zero();
  double sum_w = 0, sum_wr2 = 0;
  for (int iteration = 0; iteration < 6; ++iteration) {
    M.setZero();
    sum_w = 0;
    sum_wr2 = 0;
    int used = 0;
    for (int i = 0; i < samples.count; ++i) {
      const Vec3 l = NormalisedLine(samples.samples[static_cast<size_t>(i)], camera);
      const double r = l.dot(u);
      if (!(std::abs(r) <= sin_gate)) continue;
      const double w = 1.0 / (1.0 + (r / s) * (r / s));
      M += w * l * l.transpose();
      sum_w += w;
      sum_wr2 += w * r * r;
      ++used;
    }
    if (used < options_.min_support) return est;
    const Eigen::SelfAdjointEigenSolver<Mat3> eig(M);
    Vec3 next = eig.eigenvectors().col(0);
    if (next.dot(u) < 0) next = -next;
    const double step = std::acos(std::clamp(next.dot(u), -1.0, 1.0));
    u = next;
    if (step < 1e-6) break;
  }
  // The fit must stay inside the gate it was looked for in.
  if (std::acos(std::clamp(u.dot(predicted), -1.0, 1.0)) > gate) return est;
  int support = 0;
  for (int i = 0; i < samples.count; ++i) {
    const double r = NormalisedLine(samples.samples[static_cast<size_t>(i)], camera).dot(u);
    if (std::abs(r) <= 3.0 * s) ++support;
  }
  if (support < options_.min_support) return est;
  Vec3 a, b;
  TangentBasis(u, &a, &b);
  Eigen::Matrix2d H;
  H << a.dot(M * a), a.dot(M * b), b.dot(M * a), b.dot(M * b);
  const double sigma2 = std::max(sum_wr2 / std::max(sum_w, 1e-12), 0.25 * s * s);
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig_h(H);
  if (!(eig_h.eigenvalues()(0) > 1e-9 * std::max(eig_h.eigenvalues()(1), 1e-300))) return est;
  const Eigen::Matrix2d C = options_.cells_per_edge * sigma2 * H.inverse();
  const double max_var = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(C).eigenvalues()(1);
  const double min_sigma = DegToRad(options_.min_sigma_deg);
  est.sigma_rad = std::max(std::sqrt(std::max(max_var, 0.0)), min_sigma);
  if (!(est.sigma_rad < gate)) return est;  // not better than what was already known
  Eigen::Matrix<double, 3, 2> T;
  T.col(0) = a;
  T.col(1) = b;
  est.covariance = T * C * T.transpose();
  est.up_in_cam = u;
  est.support = support;
  est.valid = true;
  return est;
}

}  // namespace mavloc
