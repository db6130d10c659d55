#include "builder/cutouts.h"

#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

namespace mavloc {

std::string CutoutSetOptions::Check() const {
  if (yaws_deg.empty()) return "no cutout yaws";
  for (double y : yaws_deg)
    if (!std::isfinite(y)) return "cutout yaw is not finite";
  if (!std::isfinite(pitch_deg) || std::abs(pitch_deg) > 80) return "cutout pitch must be within +-80 deg";
  if (!std::isfinite(hfov_deg) || hfov_deg < 10 || hfov_deg > 150) return "cutout hfov must be within 10..150 deg";
  if (width < 16 || height < 16 || width > 8192 || height > 8192) return "cutout size must be within 16..8192 px";
  return "";
}

std::vector<CutoutSpec> MakeCutoutSpecs(const CutoutSetOptions& options) {
  std::vector<CutoutSpec> specs;
  for (double yaw : options.yaws_deg) {
    CutoutSpec s;
    s.yaw_deg = yaw;
    s.pitch_deg = options.pitch_deg;
    s.hfov_deg = options.hfov_deg;
    s.width = options.width;
    s.height = options.height;
    specs.push_back(s);
  }
  return specs;
}

namespace {
std::string AngleText(double deg, int int_width) {
  char buf[32];
  const double rounded = std::round(deg);
  if (std::abs(deg - rounded) < 1e-9)
    std::snprintf(buf, sizeof buf, "%0*d", int_width, static_cast<int>(rounded));
  else
    std::snprintf(buf, sizeof buf, "%0*.1f", int_width + 2, deg);
  return buf;
}
}  // namespace

std::string CutoutId(const std::string& pano_id, const CutoutSpec& spec) {
  return pano_id + "_y" + AngleText(spec.yaw_deg, 3) + "_p" + AngleText(spec.pitch_deg, 2);
}

void CutoutSamplingMaps(const CutoutSpec& spec, const Equirectangular& panorama, cv::Mat* map_u, cv::Mat* map_v) {
  const PinholeCamera cam = spec.Camera();
  const Mat3 pano_from_cam = spec.PanoFromCam();
  map_u->create(spec.height, spec.width, CV_32F);
  map_v->create(spec.height, spec.width, CV_32F);
  for (int v = 0; v < spec.height; ++v) {
    float* mu = map_u->ptr<float>(v);
    float* mv = map_v->ptr<float>(v);
    for (int u = 0; u < spec.width; ++u) {
      const Vec3 ray_cam((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0);
      const Vec2 p = panorama.Pixel(pano_from_cam * ray_cam);
      mu[u] = static_cast<float>(p.x());
      mv[u] = static_cast<float>(p.y());
    }
  }
}

std::vector<cv::Mat> RenderCutouts(const cv::Mat& panorama, const std::vector<CutoutSpec>& specs,
                                   CutoutInterpolation interpolation) {
  std::vector<cv::Mat> out;
  if (specs.empty()) return out;
  // Area-reduce a panorama that is much denser than the densest cutout.
  double max_focal_px = 0;
  for (const CutoutSpec& s : specs) max_focal_px = std::max(max_focal_px, s.Camera().fx);
  cv::Mat source = panorama;
  const double pano_px_per_rad = panorama.cols / (2.0 * kPi);
  if (pano_px_per_rad > 1.5 * max_focal_px) {
    const int width = 2 * static_cast<int>(std::lround(1.25 * max_focal_px * 2.0 * kPi / 2.0));
    cv::resize(panorama, source, cv::Size(width, width / 2), 0, 0, cv::INTER_AREA);
  }
  // Pad so that the longitude wraps and the poles clamp; the sampling
  // kernel (bicubic: 4 taps) never leaves the padded image.
  constexpr int kPad = 4;
  cv::Mat wrapped, padded;
  cv::copyMakeBorder(source, wrapped, 0, 0, kPad, kPad, cv::BORDER_WRAP);
  cv::copyMakeBorder(wrapped, padded, kPad, kPad, 0, 0, cv::BORDER_REPLICATE);
  const Equirectangular eq{source.cols, source.rows};
  const int flag = interpolation == CutoutInterpolation::kBicubic ? cv::INTER_CUBIC : cv::INTER_LINEAR;
  cv::Mat map_u, map_v;
  for (const CutoutSpec& spec : specs) {
    CutoutSamplingMaps(spec, eq, &map_u, &map_v);
    map_u += static_cast<float>(kPad);
    map_v += static_cast<float>(kPad);
    cv::Mat cutout;
    cv::remap(padded, cutout, map_u, map_v, flag, cv::BORDER_REPLICATE);
    out.push_back(cutout);
  }
  return out;
}

}  // namespace mavloc
