#include "builder/air_views.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include <opencv2/imgproc.hpp>

namespace mavloc {

std::string AirViewOptions::Check() const {
  if (yaws_deg.empty() || heights_m.empty()) return "air views need at least one yaw and one height";
  for (double h : heights_m)
    if (!(h > -2 && h < 100)) return "air view heights must be in (-2, 100) m above the panorama";
  if (!(hfov_deg > 10 && hfov_deg < 150)) return "air view hfov must be in (10, 150) deg";
  if (width < 64 || height < 64 || width > 4096 || height > 4096) return "air view size must be 64..4096 px";
  if (!(std::abs(pitch_deg) < 80)) return "air view pitch must be within +-80 deg";
  if (!(standoff_m > 0) || !(max_shift_m >= 0) || !(min_clearance_m >= 0) || !(facade_search_m > 0))
    return "air view standoff, shift, clearance and facade search must be positive";
  if (!(min_panorama_incidence_cos >= 0 && min_panorama_incidence_cos < 1))
    return "min_panorama_incidence_cos must be in [0, 1)";
  if (feature_margin_px < 0 || feature_margin_px > 64) return "feature_margin_px must be 0..64";
  return "";
}

std::string AirViewOptions::Text() const {
  std::ostringstream s;
  s.precision(17);
  s << "enabled=" << enabled << " yaws=";
  for (double y : yaws_deg) s << y << ",";
  s << " heights=";
  for (double h : heights_m) s << h << ",";
  s << " pitch=" << pitch_deg << " hfov=" << hfov_deg << " size=" << width << "x" << height
    << " standoff=" << standoff_m << " shift=" << max_shift_m << " clearance=" << min_clearance_m
    << " search=" << facade_search_m << " incidence=" << min_panorama_incidence_cos
    << " margin=" << feature_margin_px;
  return s.str();
}

namespace {

// The panorama's body frame made level: forward (body +y) flattened onto the
// horizontal, z up, x = right. Cutout yaw/pitch conventions then apply.
Mat3 LevelWorldFromPano(const Mat3& world_from_pano) {
  Vec3 forward = world_from_pano.col(1);
  forward.z() = 0;
  if (forward.norm() < 1e-9) forward = Vec3::UnitY();
  forward.normalize();
  const Vec3 up = Vec3::UnitZ();
  Mat3 r;
  r.col(0) = forward.cross(up);
  r.col(1) = forward;
  r.col(2) = up;
  return r;
}

std::string AirViewId(const std::string& pano_id, double yaw_deg, double height_m) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "_a%03d_h%04.1f", static_cast<int>(std::lround(yaw_deg)), height_m);
  return pano_id + buf;
}

}  // namespace

std::vector<AirView> PlanAirViews(const std::string& pano_id, const Pose& world_from_pano, const RayCaster& caster,
                                  const AirViewOptions& options) {
  std::vector<AirView> views;
  if (!options.enabled) return views;
  const Mat3 level = LevelWorldFromPano(world_from_pano.world_from_cam);
  for (double height : options.heights_m) {
    for (double yaw : options.yaws_deg) {
      CutoutSpec spec;
      spec.yaw_deg = yaw;
      spec.pitch_deg = options.pitch_deg;
      spec.hfov_deg = options.hfov_deg;
      spec.width = options.width;
      spec.height = options.height;
      AirView v;
      v.id = AirViewId(pano_id, yaw, height);
      v.yaw_deg = yaw;
      v.pitch_deg = options.pitch_deg;
      v.height_m = height;
      v.camera = spec.Camera();
      v.world_from_cam.world_from_cam = spec.WorldFromCam(level);
      const Vec3 raised = world_from_pano.position + Vec3(0, 0, height);
      // The horizontal viewing direction, and the facades ahead and behind.
      const Vec3 ahead = (level * RotZ(-DegToRad(yaw)) * Vec3::UnitY()).normalized();
      const RayHit front = caster.Cast(raised, ahead, 0.0, options.facade_search_m);
      if (front.hit) {
        const RayHit back = caster.Cast(raised, -ahead, 0.0, options.facade_search_m);
        const double room_back = back.hit ? std::max(0.0, back.distance_m - options.min_clearance_m)
                                          : options.max_shift_m;
        const double room_front = std::max(0.0, front.distance_m - options.min_clearance_m);
        v.shift_m = std::clamp(front.distance_m - options.standoff_m, -std::min(room_back, options.max_shift_m),
                               std::min(room_front, options.max_shift_m));
      }
      v.world_from_cam.position = raised + v.shift_m * ahead;
      views.push_back(v);
    }
  }
  return views;
}

double RenderAirView(const cv::Mat& panorama, const Pose& world_from_pano, const RayCaster& caster, const Mesh* mesh,
                     const AirView& view, const Vec3& origin, const AirViewOptions& options, cv::Mat* image,
                     CoordinateMap* map) {
  *map = ComputeCoordinateMap(caster, view.world_from_cam, view.camera, origin, {}, mesh);
  map->cutout_id = view.id;
  // A panorama much denser than the view is area-reduced first (no aliasing).
  cv::Mat source = panorama;
  const double pano_px_per_rad = panorama.cols / (2.0 * kPi);
  if (pano_px_per_rad > 1.5 * view.camera.fx) {
    const int w = 2 * static_cast<int>(std::lround(1.25 * view.camera.fx * kPi));
    cv::resize(panorama, source, cv::Size(w, w / 2), 0, 0, cv::INTER_AREA);
  }
  const Equirectangular eq{source.cols, source.rows};
  const Mat3 pano_from_world = world_from_pano.world_from_cam.transpose();
  const Vec3 centre = world_from_pano.position;
  const Mat3& r = view.world_from_cam.world_from_cam;
  const int w = view.camera.width, h = view.camera.height;
  cv::Mat map_u(h, w, CV_32F), map_v(h, w, CV_32F);
  cv::Mat seen(h, w, CV_8U, cv::Scalar(0));  // model point that the panorama sees well
  for (int y = 0; y < h; ++y) {
    const cv::Vec3f* e = map->enu.ptr<cv::Vec3f>(y);
    float* mu = map_u.ptr<float>(y);
    float* mv = map_v.ptr<float>(y);
    uint8_t* s = seen.ptr<uint8_t>(y);
    for (int x = 0; x < w; ++x) {
      Vec3 dir_world;
      if (e[x][0] == e[x][0]) {
        const Vec3 point = origin + Vec3(e[x][0], e[x][1], e[x][2]);
        const Vec3 d = point - centre;
        const double dist = d.norm();
        dir_world = d / dist;
        // Does the panorama see this point, and not at a grazing angle?
        const RayHit hit = caster.Cast(centre, dir_world, 0.0, dist + 0.5);
        const bool visible = hit.hit && hit.distance_m > dist - std::max(0.05, 0.01 * dist);
        if (visible && std::abs(hit.normal.dot(dir_world)) >= options.min_panorama_incidence_cos) s[x] = 255;
      } else {
        // Sky or beyond the model: as far away as the panorama's own sky.
        dir_world = r * Vec3((x - view.camera.cx) / view.camera.fx, (y - view.camera.cy) / view.camera.fy, 1.0);
      }
      const Vec2 p = eq.Pixel(pano_from_world * dir_world);
      mu[x] = static_cast<float>(p.x());
      mv[x] = static_cast<float>(p.y());
    }
  }
  // Sample with the longitude wrapping and the poles clamped.
  constexpr int kPad = 4;
  cv::Mat wrapped, padded;
  cv::copyMakeBorder(source, wrapped, 0, 0, kPad, kPad, cv::BORDER_WRAP);
  cv::copyMakeBorder(wrapped, padded, kPad, kPad, 0, 0, cv::BORDER_REPLICATE);
  map_u += static_cast<float>(kPad);
  map_v += static_cast<float>(kPad);
  cv::remap(padded, *image, map_u, map_v, cv::INTER_LINEAR, cv::BORDER_REPLICATE);

  // Features only where the view shows the right texture, away from the rest.
  cv::Mat good = seen;
  if (options.feature_margin_px > 0) {
    // Unseen model pixels and the sky both end the trusted region.
    const int k = 2 * options.feature_margin_px + 1;
    cv::erode(seen, good, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k)), cv::Point(-1, -1), 1,
              cv::BORDER_CONSTANT, cv::Scalar(0));
  }
  const float nan = std::numeric_limits<float>::quiet_NaN();
  size_t kept = 0;
  for (int y = 0; y < h; ++y) {
    const uint8_t* g = good.ptr<uint8_t>(y);
    cv::Vec3f* e = map->enu.ptr<cv::Vec3f>(y);
    float* d = map->depth.ptr<float>(y);
    for (int x = 0; x < w; ++x) {
      if (g[x]) {
        ++kept;
        continue;
      }
      e[x] = cv::Vec3f(nan, nan, nan);
      d[x] = nan;
    }
  }
  return static_cast<double>(kept) / (static_cast<double>(w) * h);
}

}  // namespace mavloc
