#include "tools/synth/preview.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <filesystem>

#include "common/dataset_io.h"
#include "common/error.h"
#include "tools/synth/city.h"
#include "tools/synth/rng.h"

namespace mavloc::synth {

namespace fs = std::filesystem;

namespace {

cv::Mat StitchPanorama(const fs::path& dataset, const PanoramaGeotag& tag) {
  if (!tag.zoom) return cv::imread((dataset / "panoramas" / (tag.pano_id + ".jpg")).string());
  const int w = 416 << *tag.zoom, h = w / 2;
  cv::Mat all((h + 511) / 512 * 512, (w + 511) / 512 * 512, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int r = 0; r * 512 < h; ++r)
    for (int c = 0; c * 512 < w; ++c) {
      const fs::path t = dataset / "panoramas" / "tiles" / tag.pano_id / std::to_string(*tag.zoom) /
                         (std::to_string(c) + "_" + std::to_string(r) + ".jpg");
      const cv::Mat tile = cv::imread(t.string());
      if (tile.empty()) throw InputError(t.string(), "missing tile");
      tile.copyTo(all(cv::Rect(c * 512, r * 512, 512, 512)));
    }
  return all(cv::Rect(0, 0, w, h)).clone();
}

}  // namespace

void WritePreviews(const Preset& preset, uint64_t seed, const std::string& dataset_dir, const std::string& out_dir) {
  const fs::path ds(dataset_dir), out(out_dir);
  fs::create_directories(out);
  const City city(preset.city, Hash(seed, 0xC17));  // the generator's city (same seed derivation)
  const auto tags = ReadPanoramaIndex((ds / "panoramas" / "index.csv").string());
  const auto truth = ReadPanoramaTruth((ds / "groundtruth" / "panoramas.csv").string());

  // ---- top view ----------------------------------------------------------------
  Vec3 lo, hi;
  city.cadastral().Bounds(&lo, &hi);
  const double m_per_px = std::max(hi.x() - lo.x(), hi.y() - lo.y()) / 900.0;
  const int W = static_cast<int>((hi.x() - lo.x()) / m_per_px) + 40, H = static_cast<int>((hi.y() - lo.y()) / m_per_px) + 40;
  cv::Mat top(H, W, CV_8UC3, cv::Scalar(70, 110, 80));
  auto px = [&](double e, double n) {
    return cv::Point(static_cast<int>((e - lo.x()) / m_per_px) + 20, static_cast<int>((hi.y() - n) / m_per_px) + 20);
  };
  for (const Street& s : city.streets()) {
    const Vec2 a = s.along_a ? Vec2(s.lo_m, s.centre_m) : Vec2(s.centre_m, s.lo_m);
    const Vec2 b = s.along_a ? Vec2(s.hi_m, s.centre_m) : Vec2(s.centre_m, s.hi_m);
    const Vec2 ea = city.WorldFromLocal(a), eb = city.WorldFromLocal(b);
    cv::line(top, px(ea.x(), ea.y()), px(eb.x(), eb.y()), cv::Scalar(90, 90, 90),
             std::max(1, static_cast<int>(s.width_m / m_per_px)), cv::LINE_AA);
  }
  for (const Building& b : city.buildings()) {
    std::vector<cv::Point> poly;
    for (const Vec2& p : b.footprint) poly.push_back(px(p.x(), p.y()));
    const cv::Scalar fill = b.roof == RoofType::kFlat     ? cv::Scalar(150, 150, 150)
                            : b.roof == RoofType::kGabled ? cv::Scalar(60, 80, 170)
                                                          : cv::Scalar(70, 120, 190);
    cv::fillConvexPoly(top, poly, fill, cv::LINE_AA);
    cv::polylines(top, poly, true, cv::Scalar(30, 30, 30), 1, cv::LINE_AA);
  }
  for (const auto& entry : fs::directory_iterator(ds / "groundtruth" / "flights")) {
    const auto frames = ReadFrameTruth(entry.path().string());
    for (size_t k = 1; k < frames.size(); ++k) {
      const Vec3& a = frames[k - 1].world_from_cam.position;
      const Vec3& b = frames[k].world_from_cam.position;
      cv::line(top, px(a.x(), a.y()), px(b.x(), b.y()), cv::Scalar(255, 200, 0), 2, cv::LINE_AA);
    }
    if (!frames.empty()) {
      const Vec3& a = frames[0].world_from_cam.position;
      cv::circle(top, px(a.x(), a.y()), 5, cv::Scalar(255, 200, 0), cv::FILLED, cv::LINE_AA);
    }
  }
  for (const auto& t : truth) {
    const Vec3& p = t.world_from_pano.position;
    cv::circle(top, px(p.x(), p.y()), 4, cv::Scalar(0, 0, 230), cv::FILLED, cv::LINE_AA);
  }
  cv::putText(top, "red dots: panoramas   blue: flights   roofs: brown gabled, orange hipped, grey flat", cv::Point(20, H - 8),
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  const int bar_px = static_cast<int>(50.0 / m_per_px);
  cv::line(top, cv::Point(20, 15), cv::Point(20 + bar_px, 15), cv::Scalar(255, 255, 255), 3);
  cv::putText(top, "50 m", cv::Point(25 + bar_px, 20), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1);
  cv::imwrite((out / "synth_topview.png").string(), top);

  // ---- panorama and cutout -------------------------------------------------------
  const size_t pick = tags.size() / 2;
  const cv::Mat pano = StitchPanorama(ds, tags[pick]);
  cv::Mat small;
  cv::resize(pano, small, cv::Size(1024, 512), 0, 0, cv::INTER_AREA);
  cv::imwrite((out / "synth_panorama.jpg").string(), small, {cv::IMWRITE_JPEG_QUALITY, 80});
  // The seed's cutout: yaw 90 deg (right of the car), pitch 20 deg, hfov 120 deg, 640 x 360.
  CutoutSpec spec;
  spec.yaw_deg = 90;
  spec.pitch_deg = 20;
  spec.hfov_deg = 120;
  const PinholeCamera cam = spec.Camera();
  const Equirectangular eq{pano.cols, pano.rows};
  cv::Mat map_x(cam.height, cam.width, CV_32F), map_y(cam.height, cam.width, CV_32F);
  const Mat3 pano_from_cam = spec.PanoFromCam();
  for (int v = 0; v < cam.height; ++v)
    for (int u = 0; u < cam.width; ++u) {
      const Vec2 p = eq.Pixel(pano_from_cam * cam.Unproject(Vec2(u, v)));
      map_x.at<float>(v, u) = static_cast<float>(p.x());
      map_y.at<float>(v, u) = static_cast<float>(p.y());
    }
  cv::Mat cutout;
  cv::remap(pano, cutout, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_WRAP);
  cv::imwrite((out / "synth_cutout.jpg").string(), cutout, {cv::IMWRITE_JPEG_QUALITY, 85});

  // ---- flight frames: 4 in a 2 x 2 grid ----------------------------------------------
  const fs::path fdir = ds / "flights" / "flight_00";
  const auto frames = ReadFrames((fdir / "frames.csv").string());
  std::vector<cv::Mat> picked;
  for (int k = 0; k < 4 && !frames.empty(); ++k) {
    const size_t i = std::min(frames.size() - 1, static_cast<size_t>(k * (frames.size() - 1) / 3));
    picked.push_back(cv::imread((fdir / "images" / frames[i].image).string()));
  }
  if (picked.size() == 4) {
    cv::Mat row0, row1, grid;
    cv::hconcat(picked[0], picked[1], row0);
    cv::hconcat(picked[2], picked[3], row1);
    cv::vconcat(row0, row1, grid);
    cv::resize(grid, grid, cv::Size(), 0.75, 0.75, cv::INTER_AREA);
    cv::imwrite((out / "synth_frames.jpg").string(), grid, {cv::IMWRITE_JPEG_QUALITY, 80});
  }
}

}  // namespace mavloc::synth
