#include "tools/synth/generator.h"

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "builder/raycaster.h"
#include "common/dataset_io.h"
#include "common/error.h"
#include "common/geodesy.h"
#include "tools/synth/paths.h"
#include "tools/synth/render.h"
#include "tools/synth/rng.h"
#include "tools/synth/sensors.h"
#include "tools/synth/shading.h"

namespace mavloc::synth {

namespace fs = std::filesystem;

std::string Preset::Check() const {
  if (panoramas < 1) return "panoramas must be >= 1";
  if (zoom < 0 || zoom > 5) return "zoom must be in [0, 5]";
  if (pano_spp < 1 || frame_spp < 1) return "samples per pixel must be >= 1";
  if (flights < 0 || frames_per_flight < 1) return "flights >= 0 and frames_per_flight >= 1";
  if (!(frame_rate_hz > 0)) return "frame_rate_hz must be > 0";
  if (city.blocks_a < 1 || city.blocks_b < 1) return "the city needs at least one block";
  if (!(city.changes >= 0 && city.changes <= 1)) return "changes must be a share in [0, 1]";
  return "";
}

Preset PresetByName(const std::string& name) {
  // <preset>-changed: the preset with a quarter of its buildings changed
  // between the panoramas and the flights (docs/synthetic_world.md).
  const std::string changed_suffix = "-changed";
  if (name.size() > changed_suffix.size() &&
      name.compare(name.size() - changed_suffix.size(), changed_suffix.size(), changed_suffix) == 0) {
    Preset p = PresetByName(name.substr(0, name.size() - changed_suffix.size()));
    p.name = name;
    p.city.changes = kChangedPresetShare;
    return p;
  }
  Preset p;
  p.name = name;
  if (name == "tiny") {
    p.city.blocks_a = 2;
    p.city.blocks_b = 2;
    p.route_rows = 1;
    p.panoramas = 5;
    p.pano_start_m = 28;
    p.pano_spp = 1;
    p.flights = 1;
    p.frames_per_flight = 30;
    p.frame_spp = 3;
  } else if (name == "small") {
    p.city.blocks_a = 4;
    p.city.blocks_b = 2;
    p.route_rows = 1;
    p.panoramas = 24;
    p.pano_start_m = 20;
    p.pano_spp = 2;
    p.flights = 1;
    p.frames_per_flight = 200;
    p.frame_spp = 4;
  } else if (name == "zurich") {
    p.city.blocks_a = 5;
    p.city.blocks_b = 5;
    p.route_rows = 4;
    p.panoramas = 113;
    p.pano_start_m = 15;
    p.pano_spp = 2;
    p.flights = 8;
    p.frames_per_flight = 260;
    p.frame_spp = 4;
  } else {
    throw InputError("--preset", "unknown preset '" + name + "' (tiny, small, zurich, each also as <name>-changed)");
  }
  return p;
}

PinholeCamera ArDroneCamera() {
  PinholeCamera c;
  c.width = 640;
  c.height = 360;
  c.fx = 558.27;
  c.fy = 558.61;
  c.cx = 329.00;
  c.cy = 178.92;
  c.dist = {-0.514, 0.277, 0.0004, -0.0001, 0};
  return c;
}

namespace {

// Progress on stderr with the elapsed wall time (stderr only: the dataset
// bytes never depend on the clock).
void Progress(bool on, const char* stage, int i, int n) {
  static const auto t0 = std::chrono::steady_clock::now();
  if (!on) return;
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::fprintf(stderr, "[mavloc-synth] %7.1f s  %s %d/%d\n", s, stage, i, n);
}

// The drone along a route: position, attitude and the look direction as
// smooth functions of time.
struct FlightPlan {
  const City* city = nullptr;
  SmoothPath path;
  double s0 = 0, speed = 2.5;
  int side = 1;                 // +1: looks at the facade on its right
  double view_m = 10;           // preferred distance to the viewed facade
  double phase[6] = {0, 0, 0, 0, 0, 0};
  std::vector<double> width_s;  // smoothed street width per metre of path
  std::vector<std::pair<double, double>> along_episodes;  // [start, end) seconds looking along the street

  double Width(double s) const {
    const int i = std::clamp(static_cast<int>(s), 0, static_cast<int>(width_s.size()) - 1);
    return width_s[i];
  }
  double AlongBlend(double t) const {
    double a = 0;
    for (const auto& [t0, t1] : along_episodes) {
      const double ramp = 3.0;
      double v = 0;
      if (t > t0 && t < t1) v = std::min({1.0, (t - t0) / ramp, (t1 - t) / ramp});
      a = std::max(a, v);
    }
    return a;
  }
  // Body pose at time t (and the AGL height), docs/dataset.md#frames-and-conventions.
  void At(double t, Vec3* position, YawPitchRoll* ypr) const {
    const double s = s0 + speed * t;
    const Vec2 c = path.Position(s);
    const Vec2 tan = path.Tangent(s);
    const Vec2 right(tan.y(), -tan.x());
    const double w = Width(s);
    const double dv = std::clamp(view_m + 1.5 * std::sin(t / 17.0 + phase[0]), 5.0, std::max(5.0, w - 4.0));
    const double across = side * (w / 2 - dv);
    const Vec2 ab = c + right * across;
    const Vec2 en = city->WorldFromLocal(ab);
    const double agl = std::clamp(10.0 + 3.6 * std::sin(t / 19.0 + phase[1]) + 1.0 * std::sin(t / 7.3 + phase[2]), 5.2, 14.8);
    *position = Vec3(en.x(), en.y(), city->terrain().HeightLocal(ab.x(), ab.y()) + agl);
    const double heading = BearingDeg(city->WorldDirFromLocal(tan));
    const double alpha = AlongBlend(t);
    ypr->yaw_deg = WrapDeg180(heading + side * 90.0 * (1 - alpha) + 4.0 * std::sin(t / 5.1 + phase[3]));
    ypr->pitch_deg = -(5.0 + 3.0 * std::sin(t / 11.0 + phase[4])) * (1 - 0.5 * alpha);
    ypr->roll_deg = 1.5 * std::sin(t / 3.7 + phase[5]) + 0.6 * std::sin(t / 1.3 + phase[0]);
  }
  Pose CamPose(double t) const {
    Vec3 p;
    YawPitchRoll a;
    At(t, &p, &a);
    Pose pose;
    pose.position = p;
    pose.world_from_cam = WorldFromCamFromBody(WorldFromBody(a));
    return pose;
  }
};

void WriteJpeg(const std::string& path, const cv::Mat& img, int quality) {
  if (!cv::imwrite(path, img, {cv::IMWRITE_JPEG_QUALITY, quality}))
    throw InputError(path, "cannot write the image");
}

// Shares of the image on building walls and on changed surfaces: primary
// rays of a grid over the image (distortion included) cast into the flight
// world.
FrameViewTruth ViewOfFrame(const City& city, const RayCaster& caster, const PinholeCamera& cam, const Pose& pose,
                           long long frame_id) {
  constexpr int kCols = 48, kRows = 27;
  const Mesh& mesh = city.world(1);
  int facade = 0, changed = 0;
  for (int r = 0; r < kRows; ++r)
    for (int c = 0; c < kCols; ++c) {
      const Vec2 px((c + 0.5) * cam.width / kCols, (r + 0.5) * cam.height / kRows);
      const Vec3 dir = pose.world_from_cam * cam.Unproject(px);
      const RayHit h = caster.Cast(pose.position, dir.normalized(), 0.0, 6000.0);
      if (!h.hit) continue;
      const int surface = mesh.material[h.triangle];
      facade += city.surfaces()[surface].kind == SurfaceKind::kWall;
      changed += city.IsChanged(surface);
    }
  FrameViewTruth v;
  v.frame_id = frame_id;
  v.facade_share = static_cast<double>(facade) / (kCols * kRows);
  v.changed_share = static_cast<double>(changed) / (kCols * kRows);
  return v;
}

void WriteChangedBuildings(const City& city, const fs::path& path) {
  std::vector<BuildingChangeTruth> rows;
  for (const Building& b : city.buildings())
    if (b.change != FacadeChange::kNone) rows.push_back({b.id, ToString(b.change), b.scaffolding});
  WriteBuildingChanges(path.string(), rows);
}

// Sensor look: vignetting and noise (per image seed), in place. The noise is
// an Irwin-Hall sum of uniforms (close to Gaussian, much cheaper per pixel).
void SensorNoise(cv::Mat* img, uint64_t seed, double sigma, double vignetting) {
  Rng rng(seed);
  auto gauss = [&rng] {
    // Sum of 4 uniforms: variance 4/12; scaled to unit variance.
    const uint64_t h = rng.Next();
    const double s = static_cast<double>(h & 0xFFFF) + static_cast<double>((h >> 16) & 0xFFFF) +
                     static_cast<double>((h >> 32) & 0xFFFF) + static_cast<double>(h >> 48);
    return (s / 65536.0 - 2.0) * 1.7320508075688772;
  };
  const double cx = img->cols / 2.0, cy = img->rows / 2.0, r2max = cx * cx + cy * cy;
  for (int v = 0; v < img->rows; ++v) {
    uint8_t* row = img->ptr<uint8_t>(v);
    for (int u = 0; u < img->cols; ++u) {
      const double r2 = ((u - cx) * (u - cx) + (v - cy) * (v - cy)) / r2max;
      const double vig = 1 - vignetting * r2;
      const double common = gauss() * sigma * 0.6;
      for (int c = 0; c < 3; ++c) {
        const double x = row[3 * u + c] * vig + common + gauss() * sigma * 0.8 + 0.5;
        row[3 * u + c] = static_cast<uint8_t>(std::clamp(x, 0.0, 255.0));
      }
    }
  }
}

}  // namespace

GenerateReport GenerateDataset(const Preset& preset, uint64_t seed, const std::string& out_dir, bool progress) {
  const std::string why = preset.Check();
  if (!why.empty()) throw InputError("preset " + preset.name, why);
  GenerateReport report;
  const fs::path out(out_dir);
  fs::create_directories(out / "model");
  fs::create_directories(out / "panoramas");
  fs::create_directories(out / "groundtruth" / "flights");

  // ---- world ---------------------------------------------------------------
  Progress(progress, "city", 0, 1);
  const City city(preset.city, Hash(seed, 0xC17));
  report.buildings = static_cast<int>(city.buildings().size());
  report.cadastral_triangles = city.cadastral().NumTriangles();
  report.world_triangles = city.world(0).NumTriangles();
  const Geodesy geodesy("EPSG:21781");

  DatasetInfo info;
  info.name = "synth-" + preset.name;
  info.crs = "EPSG:21781";
  info.description = "Synthetic quarter near ETH Zurich: " + std::to_string(report.buildings) + " buildings, " +
                     std::to_string(preset.panoramas) + " panoramas, " + std::to_string(preset.flights) +
                     " flight(s); panoramas in condition A (summer morning), flights in condition B (autumn afternoon)";
  info.generator = "mavloc-synth preset=" + preset.name + " seed=" + std::to_string(seed) +
                   " zoom=" + std::to_string(preset.zoom) + (preset.stitched ? " stitched" : "");
  const bool changed_city = preset.city.changes > 0;
  if (changed_city) {
    char share[32];
    std::snprintf(share, sizeof share, "%.3f", preset.city.changes);
    info.generator += std::string(" changes=") + share;
    info.description += "; " + std::string(share) +
                        " of the buildings changed between panoramas and flights (groundtruth/changes.csv)";
    fs::create_directories(out / "groundtruth" / "changes");
    WriteChangedBuildings(city, out / "groundtruth" / "changes.csv");
  }
  WriteDatasetInfo((out / "dataset.json").string(), info);
  WriteObj((out / "model" / "cadastral.obj").string(), city.cadastral(), 3,
           "mavloc-synth cadastral model (walls and LOD2 roofs), EPSG:21781 E N U, metres");
  WriteObj((out / "model" / "terrain.obj").string(), city.terrain_mesh(), 3,
           "mavloc-synth terrain TIN, EPSG:21781 E N U, metres");

  // ---- panoramas (condition A) -----------------------------------------------
  const SmoothPath route(SerpentineRoute(city, preset.route_rows), 7.0);
  report.route_length_m = route.Length();
  Rng prng(Hash(seed, 0x9A0));
  std::vector<double> pano_s;
  double s = preset.pano_start_m;
  for (int i = 0; i < preset.panoramas; ++i) {
    pano_s.push_back(std::min(s, route.Length() - 1.0));
    s += prng.Uniform(10.0, 15.0);
  }
  if (s - 15.0 > route.Length())
    std::fprintf(stderr, "[mavloc-synth] warning: the route (%.0f m) is shorter than the panorama path\n",
                 route.Length());
  const GeotagErrorModel geo_model = GeotagErrorModel::Calibrated();
  const std::vector<GeotagError> geo_err = geo_model.Sample(preset.panoramas, prng);
  {
    const RayCaster caster_a(city.world(0));
    const Shader shader_a(city, caster_a, Appearance::ConditionA(seed));
    std::vector<PanoramaGeotag> tags;
    std::vector<PanoramaTruth> truth;
    const int width = 416 << preset.zoom, height = width / 2;
    for (int i = 0; i < preset.panoramas; ++i) {
      Progress(progress, "panorama", i + 1, preset.panoramas);
      char id[32];
      std::snprintf(id, sizeof id, "pano_%03d", i);
      const double si = pano_s[i];
      const Vec2 tan = route.Tangent(si);
      const Vec2 ab = route.Position(si) + route.Right(si) * 0.4;  // clear of parked cars on both sides
      const Vec2 en = city.WorldFromLocal(ab);
      const double ground = city.terrain().HeightLocal(ab.x(), ab.y());
      const Vec2 ahead = ab + tan * 2.0, side = ab + Vec2(tan.y(), -tan.x()) * 1.0;
      const double slope = (city.terrain().HeightLocal(ahead.x(), ahead.y()) - ground) / 2.0;
      const double cross = (city.terrain().HeightLocal(side.x(), side.y()) - ground) / 1.0;
      YawPitchRoll ypr;
      ypr.yaw_deg = WrapDeg180(BearingDeg(city.WorldDirFromLocal(tan)) + prng.Normal(0, 0.4));
      ypr.pitch_deg = RadToDeg(std::atan(slope)) + prng.Normal(0, 0.4);
      ypr.roll_deg = -RadToDeg(std::atan(cross)) + prng.Normal(0, 0.4);
      PanoramaTruth t;
      t.pano_id = id;
      t.world_from_pano.position = Vec3(en.x(), en.y(), ground + preset.pano_height_m + prng.Normal(0, 0.02));
      t.world_from_pano.world_from_cam = WorldFromBody(ypr);
      truth.push_back(t);
      // Geotag = truth + provider error; some without height.
      PanoramaGeotag g;
      g.pano_id = id;
      const Vec3 noisy = t.world_from_pano.position + geo_err[i].position_m;
      const Vec3 llh = geodesy.Wgs84FromWorld(noisy);
      g.lat_deg = llh.x();
      g.lon_deg = llh.y();
      if (prng.Uniform() > 0.2) g.height_m = noisy.z();
      g.orientation = {WrapDeg180(ypr.yaw_deg + geo_err[i].angles.yaw_deg), ypr.pitch_deg + geo_err[i].angles.pitch_deg,
                       ypr.roll_deg + geo_err[i].angles.roll_deg};
      if (!preset.stitched) g.zoom = preset.zoom;
      g.captured = "2026-06-14";
      tags.push_back(g);

      cv::Mat pano = RenderEquirect(shader_a, t.world_from_pano.world_from_cam, t.world_from_pano.position, width,
                                    preset.pano_spp, Hash(seed, 0x9A1, i), preset.threads);
      SensorNoise(&pano, Hash(seed, 0x9A2, i), 1.2, 0.0);
      if (preset.stitched) {
        WriteJpeg((out / "panoramas" / (std::string(id) + ".jpg")).string(), pano, 92);
      } else {
        const fs::path dir = out / "panoramas" / "tiles" / id / std::to_string(preset.zoom);
        fs::create_directories(dir);
        const int cols = (width + 511) / 512, rows = (height + 511) / 512;
        for (int r = 0; r < rows; ++r)
          for (int c = 0; c < cols; ++c) {
            cv::Mat tile(512, 512, CV_8UC3, cv::Scalar(0, 0, 0));
            const cv::Rect src(c * 512, r * 512, std::min(512, width - c * 512), std::min(512, height - r * 512));
            pano(src).copyTo(tile(cv::Rect(0, 0, src.width, src.height)));
            WriteJpeg((dir / (std::to_string(c) + "_" + std::to_string(r) + ".jpg")).string(), tile, 90);
          }
      }
    }
    WritePanoramaIndex((out / "panoramas" / "index.csv").string(), tags);
    WritePanoramaTruth((out / "groundtruth" / "panoramas.csv").string(), truth);
    report.panoramas = preset.panoramas;
  }

  // ---- flights (condition B) --------------------------------------------------
  if (preset.flights > 0) {
    const RayCaster caster_b(city.world(1));
    const Shader shader_b(city, caster_b, Appearance::ConditionB(seed));
    const PinholeCamera cam = ArDroneCamera();
    const CameraRays rays = CameraRays::Make(cam, preset.frame_spp, Hash(seed, 0xCA3), preset.threads);
    const GpsModel gps_model;
    const MagnetometerModel mag_model;
    const SonarModel sonar;
    const double dt = 1.0 / preset.frame_rate_hz;
    for (int f = 0; f < preset.flights; ++f) {
      Rng frng(Hash(seed, 0xF11, f));
      char fid[32];
      std::snprintf(fid, sizeof fid, "flight_%02d", f);
      const fs::path fdir = out / "flights" / fid;
      fs::create_directories(fdir / "images");
      FlightPlan plan;
      plan.city = &city;
      const bool reverse = f % 2 == 1;
      std::vector<Vec2> wp = SerpentineRoute(city, preset.route_rows);
      if (reverse) std::reverse(wp.begin(), wp.end());
      plan.path = SmoothPath(wp, 8.0);
      plan.speed = frng.Uniform(2.0, 3.0);
      const double len = plan.speed * dt * preset.frames_per_flight;
      const double span = std::max(0.0, plan.path.Length() - len - 20.0);
      if (preset.flights == 1) {
        plan.s0 = std::clamp(preset.pano_start_m - 8.0, 0.0, span + 10.0);
      } else {
        plan.s0 = 10.0 + span * (static_cast<double>(f / 2) / std::max(1, (preset.flights - 1) / 2)) * 0.9 +
                  frng.Uniform(0, 10);
      }
      plan.side = frng.Chance(0.5) ? 1 : -1;
      plan.view_m = frng.Uniform(7.0, 12.0);
      for (double& ph : plan.phase) ph = frng.Uniform(0, 2 * kPi);
      // Street width per metre of path, smoothed over +-10 m.
      const int nw = static_cast<int>(plan.path.Length()) + 2;
      std::vector<double> raw(nw);
      for (int k = 0; k < nw; ++k) {
        const double w = city.StreetWidthAtLocal(plan.path.Position(k));
        raw[k] = w > 0 ? w : 12.0;
      }
      plan.width_s.resize(nw);
      for (int k = 0; k < nw; ++k) {
        double sum = 0, cnt = 0;
        for (int j = std::max(0, k - 10); j <= std::min(nw - 1, k + 10); ++j) {
          sum += std::min(raw[j], raw[k] + 2);  // crossings do not pull the drone into the middle
          ++cnt;
        }
        plan.width_s[k] = sum / cnt;
      }
      const double duration = dt * preset.frames_per_flight;
      for (double t0 = 8.0 + frng.Uniform(0, 2); t0 < duration; t0 += frng.Uniform(40, 60))
        plan.along_episodes.push_back({t0, t0 + frng.Uniform(8, 12)});
      report.flight_length_m += len;

      std::vector<double> times;
      for (int k = 0; k < preset.frames_per_flight; ++k) times.push_back(k * dt);
      const auto gps_err = gps_model.Sample(times, frng);
      const double mag_bias = (frng.Chance(0.5) ? 1 : -1) * frng.Uniform(mag_model.bias_lo_deg, mag_model.bias_hi_deg);
      std::vector<FrameRecord> frames;
      std::vector<FrameTruth> truth;
      std::vector<FrameViewTruth> views;
      for (int k = 0; k < preset.frames_per_flight; ++k) {
        if (k % 10 == 0 || k + 1 == preset.frames_per_flight)
          Progress(progress, fid, k + 1, preset.frames_per_flight);
        const double t = times[k];
        Vec3 pos;
        YawPitchRoll ypr;
        plan.At(t, &pos, &ypr);
        FrameTruth ft;
        ft.frame_id = k;
        ft.t_s = t;
        ft.world_from_cam.position = pos;
        ft.world_from_cam.world_from_cam = WorldFromCamFromBody(WorldFromBody(ypr));
        ft.body = ypr;
        truth.push_back(ft);
        if (changed_city) views.push_back(ViewOfFrame(city, caster_b, cam, ft.world_from_cam, k));
        // Motion blur: the samples of a pixel are spread over the exposure.
        const double exposure = frng.Uniform(0.010, 0.025);
        std::vector<Pose> sub;
        for (int j = 0; j < preset.frame_spp; ++j)
          sub.push_back(plan.CamPose(t + ((j + 0.5) / preset.frame_spp - 0.5) * exposure));
        cv::Mat img = RenderCamera(shader_b, rays, sub, preset.threads);
        SensorNoise(&img, Hash(seed, 0xF12, f * 100000 + k), 2.5, 0.22);
        char name[32];
        std::snprintf(name, sizeof name, "%06d.jpg", k);
        WriteJpeg((fdir / "images" / name).string(), img, 85);
        FrameRecord fr;
        fr.frame_id = k;
        fr.t_s = t;
        fr.image = name;
        if (gps_err[k]) {
          const Vec3 llh = geodesy.Wgs84FromWorld(pos + *gps_err[k]);
          fr.gps_lat_deg = llh.x();
          fr.gps_lon_deg = llh.y();
          fr.gps_height_m = llh.z();
        }
        fr.mag_yaw_deg = WrapDeg180(ypr.yaw_deg + mag_bias + frng.Normal(0, mag_model.noise_deg));
        const RayHit down = caster_b.Cast(pos, Vec3(0, 0, -1), 0.0, 100.0);
        const double sonar_noise = frng.Normal(0, sonar.noise_m);
        if (down.hit && down.distance_m <= sonar.range_m) fr.agl_m = down.distance_m + sonar_noise;
        frames.push_back(fr);
        ++report.frames;
      }
      CameraInfo ci;
      ci.camera = cam;
      WriteCameraYaml((fdir / "camera.yaml").string(), ci);
      WriteFrames((fdir / "frames.csv").string(), frames);
      WriteFrameTruth((out / "groundtruth" / "flights" / (std::string(fid) + ".csv")).string(), truth);
      if (changed_city) WriteFrameViews((out / "groundtruth" / "changes" / (std::string(fid) + ".csv")).string(), views);
    }
  }
  return report;
}

}  // namespace mavloc::synth
