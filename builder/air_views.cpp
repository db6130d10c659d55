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
  if (consistency_neighbours < 0 || consistency_neighbours > 8) return "consistency_neighbours must be 0..8";
  if (!(max_neighbour_distance_m > 0)) return "max_neighbour_distance_m must be > 0";
  if (consistency_window_px < 3 || consistency_window_px > 31 || consistency_window_px % 2 == 0)
    return "consistency_window_px must be odd, 3..31";
  if (!(min_consistency_ncc > -1 && min_consistency_ncc < 1)) return "min_consistency_ncc must be in (-1, 1)";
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
    << " margin=" << feature_margin_px << " consistency=" << consistency_neighbours << "," << max_neighbour_distance_m << "," << consistency_window_px << "," << min_consistency_ncc;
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

namespace {

// The view's pixels as one panorama shows them, and where that panorama sees
// the model point of the pixel well (visible, not grazing).
void SampleFromPanorama(const PanoramaImage& pano, const RayCaster& caster, const AirView& view,
                        const CoordinateMap& map, const AirViewOptions& options, cv::Mat* image, cv::Mat* seen) {
  // A panorama much denser than the view is area-reduced first (no aliasing).
  cv::Mat source = *pano.image;
  const double pano_px_per_rad = source.cols / (2.0 * kPi);
  if (pano_px_per_rad > 1.5 * view.camera.fx) {
    const int w = 2 * static_cast<int>(std::lround(1.25 * view.camera.fx * kPi));
    cv::resize(*pano.image, source, cv::Size(w, w / 2), 0, 0, cv::INTER_AREA);
  }
  const Equirectangular eq{source.cols, source.rows};
  const Mat3 pano_from_world = pano.world_from_pano.world_from_cam.transpose();
  const Vec3 centre = pano.world_from_pano.position;
  const Mat3& r = view.world_from_cam.world_from_cam;
  const int w = view.camera.width, h = view.camera.height;
  cv::Mat map_u(h, w, CV_32F), map_v(h, w, CV_32F);
  seen->create(h, w, CV_8U);
  seen->setTo(0);
  for (int y = 0; y < h; ++y) {
    const cv::Vec3f* e = map.enu.ptr<cv::Vec3f>(y);
    float* mu = map_u.ptr<float>(y);
    float* mv = map_v.ptr<float>(y);
    uint8_t* s = seen->ptr<uint8_t>(y);
    for (int x = 0; x < w; ++x) {
      Vec3 dir_world;
      if (e[x][0] == e[x][0]) {
        const Vec3 point = map.origin + Vec3(e[x][0], e[x][1], e[x][2]);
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
}

// Grey, float, blurred: the comparison must forgive the 1-2 px by which two
// panoramas place the same texture (sampling, facade relief the model lacks)
// and catch the metres by which they place an object the model lacks.
cv::Mat GrayFloatBlurred(const cv::Mat& image) {
  cv::Mat gray, f, blurred;
  if (image.channels() == 3) cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  else if (image.channels() == 4) cv::cvtColor(image, gray, cv::COLOR_BGRA2GRAY);
  else gray = image;
  gray.convertTo(f, CV_32F);
  cv::GaussianBlur(f, blurred, cv::Size(0, 0), 2.0);
  return blurred;
}

// Normalised cross-correlation of window x window patches around every pixel.
// Flat patches (both with a standard deviation under 2 grey levels) count as
// agreeing when their means agree within 12 levels: plain plaster carries no
// features anyway, and must not end the trusted region around its windows.
cv::Mat PatchAgreement(const cv::Mat& a, const cv::Mat& b, int window, double min_ncc) {
  const cv::Size k(window, window);
  cv::Mat ma, mb, maa, mbb, mab;
  cv::boxFilter(a, ma, CV_32F, k);
  cv::boxFilter(b, mb, CV_32F, k);
  cv::boxFilter(a.mul(a), maa, CV_32F, k);
  cv::boxFilter(b.mul(b), mbb, CV_32F, k);
  cv::boxFilter(a.mul(b), mab, CV_32F, k);
  cv::Mat agree(a.size(), CV_8U, cv::Scalar(0));
  for (int y = 0; y < a.rows; ++y) {
    const float *pa = ma.ptr<float>(y), *pb = mb.ptr<float>(y), *paa = maa.ptr<float>(y), *pbb = mbb.ptr<float>(y),
                *pab = mab.ptr<float>(y);
    uint8_t* o = agree.ptr<uint8_t>(y);
    for (int x = 0; x < a.cols; ++x) {
      const double va = std::max(0.0, double(paa[x]) - double(pa[x]) * pa[x]);
      const double vb = std::max(0.0, double(pbb[x]) - double(pb[x]) * pb[x]);
      const double cov = double(pab[x]) - double(pa[x]) * pb[x];
      if (va < 4 && vb < 4) {
        o[x] = std::abs(pa[x] - pb[x]) < 12 ? 255 : 0;
      } else {
        o[x] = cov / std::sqrt(va * vb + 1e-6) >= min_ncc ? 255 : 0;
      }
    }
  }
  return agree;
}

}  // namespace

double RenderAirView(const PanoramaImage& panorama, const std::vector<PanoramaImage>& neighbours,
                     const RayCaster& caster, const Mesh* mesh, const AirView& view, const Vec3& origin,
                     const AirViewOptions& options, cv::Mat* image, CoordinateMap* map) {
  *map = ComputeCoordinateMap(caster, view.world_from_cam, view.camera, origin, {}, mesh);
  map->cutout_id = view.id;
  cv::Mat seen;
  SampleFromPanorama(panorama, caster, view, *map, options, image, &seen);
  const int w = view.camera.width, h = view.camera.height;
  cv::Mat confirmed(h, w, CV_8U, cv::Scalar(0));
  if (!neighbours.empty()) {
    // Confirmed: seen by this panorama and by a neighbour that shows the
    // same texture there.
    const cv::Mat own = GrayFloatBlurred(*image);
    for (const PanoramaImage& other : neighbours) {
      cv::Mat other_image, other_seen;
      SampleFromPanorama(other, caster, view, *map, options, &other_image, &other_seen);
      const cv::Mat agree = PatchAgreement(own, GrayFloatBlurred(other_image), options.consistency_window_px,
                                           options.min_consistency_ncc);
      confirmed |= (other_seen & agree);
    }
  }
  // Features only where the view shows the right texture, away from the rest.
  cv::Mat good = seen;
  if (options.feature_margin_px > 0) {
    // Unseen model pixels and the sky both end the trusted region.
    const int k = 2 * options.feature_margin_px + 1;
    cv::erode(seen, good, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k)), cv::Point(-1, -1), 1,
              cv::BORDER_CONSTANT, cv::Scalar(0));
  }
  if (!neighbours.empty()) {
    // Unrelated textures still pass the correlation test now and then, in
    // isolated pixels: an opening (erode, then dilate) removes those and
    // keeps the confirmed regions whole.
    cv::Mat opened;
    cv::morphologyEx(confirmed, opened, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(7, 7)));
    good &= opened;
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
