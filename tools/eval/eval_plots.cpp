#include "tools/eval/eval_plots.h"

#include <Eigen/Eigenvalues>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <unordered_map>

#include "builder/mesh.h"
#include "common/csv.h"
#include "common/error.h"
#include "common/geodesy.h"

namespace mavloc {

namespace fs = std::filesystem;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int kShift = 4;  // sub-pixel bits of every OpenCV drawing call
constexpr double kShiftScale = 1 << kShift;
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kSigma95 = 1.96;  // two-sided 95% of a normal variable

// ---- what is drawn ----------------------------------------------------------

struct Sample {
  long long frame_id = 0;
  double t_s = kNaN;
  Vec3 world = Vec3::Zero();
  Vec3 sigma_m = Vec3::Constant(kNaN);  // standard deviations of E, N, U from poses.csv, NaN if unknown
};
using Segment = std::vector<Sample>;

struct Fix {
  Sample sample;
  const PoseRecord* row = nullptr;
  bool has_truth = false;
  Vec3 truth = Vec3::Zero();
};

// The series of the pictures, collected once from the inputs.
struct Collected {
  Segment truth;
  std::vector<Segment> fused;  // broken where a row without a pose lies between
  std::vector<Fix> fixes;      // source=global, status ok
  std::vector<Segment> gps;    // broken where frames have no GPS
  std::vector<std::vector<Segment>> extra;
  size_t fused_rows = 0, gps_points = 0;
};

bool Finite(const Vec3& p) { return std::isfinite(p.x()) && std::isfinite(p.y()); }

Collected Collect(const PlotInputs& in, std::vector<std::string>* messages) {
  auto say = [&](const std::string& m) {
    if (messages) messages->push_back(m);
  };
  Collected c;
  std::unordered_map<long long, size_t> truth_of;
  for (size_t i = 0; i < in.truth.size(); ++i) {
    const FrameTruth& t = in.truth[i];
    truth_of[t.frame_id] = i;
    c.truth.push_back({t.frame_id, t.t_s, t.world_from_cam.position});
  }
  if (in.truth.empty()) say("no ground truth: the true path is not drawn");

  // Fused path and fixes from poses.csv, in row order.
  Segment current;
  auto close_segment = [](Segment* s, std::vector<Segment>* out) {
    if (!s->empty()) out->push_back(std::move(*s));
    s->clear();
  };
  for (const PoseRecord& r : in.poses) {
    const bool pose = r.status == PoseStatus::kOk && r.has_pose && Finite(r.world_from_cam.position);
    if (!pose) {
      close_segment(&current, &c.fused);
      continue;
    }
    Sample s{r.frame_id, r.t_s, r.world_from_cam.position};
    for (int k = 0; k < 3; ++k)
      if (std::isfinite(r.covariance(k, k)) && r.covariance(k, k) >= 0) s.sigma_m[k] = std::sqrt(r.covariance(k, k));
    if (r.source == PoseSource::kTracked) {
      current.push_back(s);
      ++c.fused_rows;
    } else if (r.source == PoseSource::kGlobal) {
      Fix f;
      f.sample = s;
      f.row = &r;
      auto it = truth_of.find(r.frame_id);
      if (it != truth_of.end()) {
        f.has_truth = true;
        f.truth = in.truth[it->second].world_from_cam.position;
      }
      c.fixes.push_back(f);
    }
  }
  close_segment(&current, &c.fused);
  if (in.poses.empty()) say("poses.csv has no rows: no fused path, no fixes");
  else {
    if (c.fused_rows == 0) say("no rows with source=tracked: no fused path");
    if (c.fixes.empty()) say("no global fixes with status ok: the ellipse view shows the true path only");
  }
  if (!in.truth.empty()) {
    std::unordered_map<long long, char> has_row;
    for (const PoseRecord& r : in.poses) has_row[r.frame_id] = 1;
    size_t missing = 0;
    for (const FrameTruth& t : in.truth) missing += has_row.count(t.frame_id) ? 0 : 1;
    if (missing) say(std::to_string(missing) + " ground-truth frames have no row in poses.csv");
  }

  // GPS log through the dataset's CRS.
  size_t with_gps = 0;
  for (const FrameRecord& f : in.frames) with_gps += (f.gps_lat_deg && f.gps_lon_deg) ? 1 : 0;
  if (with_gps) {
    std::unique_ptr<Geodesy> geo;
    try {
      geo = std::make_unique<Geodesy>(in.crs);
    } catch (const InputError& e) {
      say(std::string("GPS log not drawn: ") + e.what());
    }
    if (geo) {
      Segment seg;
      for (const FrameRecord& f : in.frames) {
        if (!(f.gps_lat_deg && f.gps_lon_deg)) {
          close_segment(&seg, &c.gps);
          continue;
        }
        Vec3 w = geo->WorldFromWgs84(*f.gps_lat_deg, *f.gps_lon_deg, f.gps_height_m.value_or(0.0));
        if (!f.gps_height_m) w.z() = kNaN;
        if (!Finite(w)) {
          close_segment(&seg, &c.gps);
          continue;
        }
        seg.push_back({f.frame_id, f.t_s, w});
        ++c.gps_points;
      }
      close_segment(&seg, &c.gps);
    }
  } else {
    say("frames.csv has no GPS fixes: no GPS log");
  }

  // Extra paths; time stamps from frames.csv or the truth where missing.
  std::unordered_map<long long, double> t_of;
  for (const FrameTruth& t : in.truth) t_of[t.frame_id] = t.t_s;
  for (const FrameRecord& f : in.frames) t_of[f.frame_id] = f.t_s;
  for (const NamedPath& p : in.extra_paths) {
    std::vector<Segment> segs(1);
    for (size_t i = 0; i < p.world.size(); ++i) {
      Sample s{i < p.frame_ids.size() ? p.frame_ids[i] : 0, i < p.t_s.size() ? p.t_s[i] : kNaN, p.world[i]};
      if (!std::isfinite(s.t_s)) {
        auto it = t_of.find(s.frame_id);
        if (it != t_of.end()) s.t_s = it->second;
      }
      if (!Finite(s.world)) {
        if (!segs.back().empty()) segs.emplace_back();
        continue;
      }
      segs.back().push_back(s);
    }
    if (segs.back().empty()) segs.pop_back();
    if (segs.empty()) say("extra path '" + p.name + "' has no points");
    c.extra.push_back(std::move(segs));
  }
  return c;
}

// ---- drawing helpers ----------------------------------------------------------

cv::Point Px(const cv::Point2d& p) {
  // Clamped so that far-away points cannot overflow OpenCV's fixed point.
  const double lim = 1e6;
  return {static_cast<int>(std::lround(std::clamp(p.x, -lim, lim) * kShiftScale)),
          static_cast<int>(std::lround(std::clamp(p.y, -lim, lim) * kShiftScale))};
}

void Line(cv::Mat& img, const cv::Point2d& a, const cv::Point2d& b, const cv::Scalar& c, int thickness) {
  cv::line(img, Px(a), Px(b), c, thickness, cv::LINE_AA, kShift);
}

void Dot(cv::Mat& img, const cv::Point2d& p, double radius_px, const cv::Scalar& c) {
  cv::circle(img, Px(p), static_cast<int>(radius_px * kShiftScale), c, cv::FILLED, cv::LINE_AA, kShift);
}

void Text(cv::Mat& img, const std::string& s, cv::Point origin, double scale = 0.5,
          const cv::Scalar& c = plot_colour::kText, int thickness = 1) {
  cv::putText(img, s, origin, kFont, scale, c, thickness, cv::LINE_AA);
}

cv::Size TextSize(const std::string& s, double scale = 0.5, int thickness = 1) {
  int baseline = 0;
  return cv::getTextSize(s, kFont, scale, thickness, &baseline);
}

// Text on a filled box, so it stays readable over buildings and paths.
void BoxedText(cv::Mat& img, const std::string& s, cv::Point origin, double scale = 0.5) {
  const cv::Size sz = TextSize(s, scale);
  cv::rectangle(img, cv::Rect(origin.x - 3, origin.y - sz.height - 4, sz.width + 6, sz.height + 8),
                cv::Scalar(255, 255, 255), cv::FILLED);
  Text(img, s, origin, scale);
}

// 1, 2, 5 x 10^k closest above raw.
double NiceStep(double raw) {
  if (!(raw > 0) || !std::isfinite(raw)) return 1;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * p >= raw) return m * p;
  return 10 * p;
}

std::string Format(const char* fmt, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

std::string Count(const std::string& what, size_t n) { return what + " (" + std::to_string(n) + ")"; }

// Decimals that tell ticks of this step apart.
const char* TickFormat(double step) { return step >= 1 ? "%.0f" : step >= 0.1 ? "%.1f" : "%.2f"; }

void DrawPolyline(cv::Mat& img, const GroundView& v, const Segment& s, const cv::Scalar& c, int thickness) {
  for (size_t k = 1; k < s.size(); ++k)
    Line(img, v.PixelFromWorld(s[k - 1].world.x(), s[k - 1].world.y()),
         v.PixelFromWorld(s[k].world.x(), s[k].world.y()), c, thickness);
  if (s.size() == 1) Dot(img, v.PixelFromWorld(s[0].world.x(), s[0].world.y()), thickness, c);
}

void DrawBuildings(cv::Mat& img, const GroundView& v, const PlotInputs& in) {
  // Filled without anti-aliasing: neighbouring triangles leave no seams.
  for (const auto& t : in.building_triangles) {
    cv::Point p[3];
    for (int k = 0; k < 3; ++k) p[k] = Px(v.PixelFromWorld(t[k].x(), t[k].y()));
    cv::fillConvexPoly(img, p, 3, plot_colour::kBuilding, cv::LINE_8, kShift);
  }
  for (const auto& e : in.building_outlines)
    Line(img, v.PixelFromWorld(e[0].x(), e[0].y()), v.PixelFromWorld(e[1].x(), e[1].y()), plot_colour::kBuildingOutline,
         1);
}

// Grid lines every nice step with world coordinates written at the top and
// left edges.
void DrawGrid(cv::Mat& img, const GroundView& v) {
  const double width_m = img.cols / v.px_per_m;
  const double step = NiceStep(width_m / 7);
  const Vec2 lo = v.WorldFromPixel({0, double(img.rows)}), hi = v.WorldFromPixel({double(img.cols), 0});
  for (double e = std::ceil(lo.x() / step) * step; e <= hi.x(); e += step) {
    const double x = v.PixelFromWorld(e, 0).x;
    Line(img, {x, 0}, {x, double(img.rows)}, plot_colour::kGrid, 1);
  }
  for (double n = std::ceil(lo.y() / step) * step; n <= hi.y(); n += step) {
    const double y = v.PixelFromWorld(0, n).y;
    Line(img, {0, y}, {double(img.cols), y}, plot_colour::kGrid, 1);
  }
  // Labels after all lines, so no line crosses a label.
  for (double e = std::ceil(lo.x() / step) * step; e <= hi.x(); e += step) {
    const double x = v.PixelFromWorld(e, 0).x;
    const std::string s = "E " + Format(TickFormat(step), e);
    if (x + TextSize(s, 0.4).width + 4 < img.cols) Text(img, s, cv::Point(int(x) + 3, img.rows - 6), 0.4);
  }
  for (double n = std::ceil(lo.y() / step) * step; n <= hi.y(); n += step) {
    const double y = v.PixelFromWorld(0, n).y;
    if (y > 100 && y < img.rows - 75) Text(img, "N " + Format(TickFormat(step), n), cv::Point(4, int(y) - 4), 0.4);
  }
}

// Scale bar (about a fifth of the width, alternating black and white halves)
// in the bottom-left corner.
void DrawScaleBar(cv::Mat& img, const GroundView& v) {
  const double len_m = NiceStep(img.cols / v.px_per_m / 6);
  const double len_px = len_m * v.px_per_m;
  const cv::Point2d a(20, img.rows - 40.0);
  cv::rectangle(img, cv::Rect(int(a.x) - 8, int(a.y) - 24, int(len_px) + 80, 40), cv::Scalar(255, 255, 255), cv::FILLED);
  cv::rectangle(img, Px(a + cv::Point2d(0, -4)), Px(a + cv::Point2d(len_px, 4)), cv::Scalar(0, 0, 0), 1, cv::LINE_AA,
                kShift);
  cv::rectangle(img, Px(a + cv::Point2d(0, -4)), Px(a + cv::Point2d(len_px / 2, 4)), cv::Scalar(0, 0, 0), cv::FILLED,
                cv::LINE_AA, kShift);
  const std::string s = Format(len_m >= 1 ? "%.0f m" : "%.1f m", len_m);
  Text(img, s, cv::Point(int(a.x + len_px) + 8, int(a.y) + 5), 0.5);
  Text(img, "0", cv::Point(int(a.x) - 4, int(a.y) - 9), 0.4);
}

// North arrow (grid north is up) below the top-left corner.
void DrawNorthArrow(cv::Mat& img, cv::Point2d base) {
  cv::rectangle(img, cv::Rect(int(base.x) - 16, int(base.y) - 62, 32, 70), cv::Scalar(255, 255, 255), cv::FILLED);
  const cv::Point2d tip = base + cv::Point2d(0, -44);
  cv::Point tri[3] = {Px(tip), Px(base + cv::Point2d(-9, -18)), Px(base + cv::Point2d(9, -18))};
  cv::fillConvexPoly(img, tri, 3, cv::Scalar(0, 0, 0), cv::LINE_AA, kShift);
  Line(img, base, base + cv::Point2d(0, -20), cv::Scalar(0, 0, 0), 3);
  Text(img, "N", cv::Point(int(base.x) - 6, int(base.y) - 47), 0.5, cv::Scalar(0, 0, 0), 2);
}

struct LegendEntry {
  std::string label;
  cv::Scalar colour;
  enum Kind { kLine, kDot, kEllipse, kNote } kind;
  int thickness = 2;
};

// A boxed legend whose top-right corner is at (right, top).
void DrawLegend(cv::Mat& img, const std::vector<LegendEntry>& entries, int right, int top) {
  int w = 0;
  for (const auto& e : entries) w = std::max(w, TextSize(e.label).width);
  const int row = 22, swatch = 34;
  const int box_w = w + swatch + 24, box_h = row * static_cast<int>(entries.size()) + 12;
  const cv::Rect box(right - box_w, top, box_w, box_h);
  cv::rectangle(img, box, cv::Scalar(255, 255, 255), cv::FILLED);
  cv::rectangle(img, box, cv::Scalar(120, 120, 120), 1);
  for (size_t i = 0; i < entries.size(); ++i) {
    const auto& e = entries[i];
    const double y = top + 6 + row * (i + 0.5);
    const double x0 = box.x + 8;
    if (e.kind == LegendEntry::kLine) Line(img, {x0, y}, {x0 + swatch - 8, y}, e.colour, e.thickness);
    if (e.kind == LegendEntry::kDot) Dot(img, {x0 + (swatch - 8) / 2.0, y}, 4, e.colour);
    if (e.kind == LegendEntry::kEllipse)
      cv::ellipse(img, Px({x0 + (swatch - 8) / 2.0, y}), cv::Size(int(12 * kShiftScale), int(6 * kShiftScale)), 20, 0,
                  360, e.colour, 1, cv::LINE_AA, kShift);
    Text(img, e.label, cv::Point(int(x0) + swatch, int(y) + 5));
  }
}

std::string CrsName(const std::string& crs) {
  std::string up = crs;
  for (char& ch : up) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  if (up == "EPSG:21781") return "CH1903 / LV03 (EPSG:21781)";
  if (up == "EPSG:2056") return "CH1903+ / LV95 (EPSG:2056)";
  return crs;
}

void ExtendBox(const Vec3& p, Vec2* lo, Vec2* hi) {
  lo->x() = std::min(lo->x(), p.x());
  lo->y() = std::min(lo->y(), p.y());
  hi->x() = std::max(hi->x(), p.x());
  hi->y() = std::max(hi->y(), p.y());
}

bool Inside(const Vec3& p, const Vec2& lo, const Vec2& hi, double margin) {
  return p.x() >= lo.x() - margin && p.x() <= hi.x() + margin && p.y() >= lo.y() - margin && p.y() <= hi.y() + margin;
}

// All positions of the non-truth series.
std::vector<Vec3> OtherPoints(const Collected& c) {
  std::vector<Vec3> out;
  for (const auto& s : c.fused)
    for (const auto& p : s) out.push_back(p.world);
  for (const auto& f : c.fixes) out.push_back(f.sample.world);
  for (const auto& s : c.gps)
    for (const auto& p : s) out.push_back(p.world);
  for (const auto& e : c.extra)
    for (const auto& s : e)
      for (const auto& p : s) out.push_back(p.world);
  return out;
}

GroundView TopView(const PlotInputs& in, const Collected& c, const PlotOptions& o, size_t* outside) {
  const double inf = std::numeric_limits<double>::infinity();
  Vec2 lo(inf, inf), hi(-inf, -inf);
  for (const auto& s : c.truth) ExtendBox(s.world, &lo, &hi);
  const std::vector<Vec3> others = OtherPoints(c);
  const bool have_truth = !c.truth.empty();
  const Vec2 tlo = lo, thi = hi;
  size_t out = 0;
  for (const Vec3& p : others) {
    if (!have_truth || Inside(p, tlo, thi, o.topview_outlier_m)) ExtendBox(p, &lo, &hi);
    else ++out;
  }
  if (!(lo.x() <= hi.x())) {  // nothing to show but the buildings
    for (const auto& t : in.building_triangles)
      for (const auto& p : t) ExtendBox(Vec3(p.x(), p.y(), 0), &lo, &hi);
  }
  if (!(lo.x() <= hi.x())) lo = hi = Vec2::Zero();
  if (outside) *outside = out;
  return FitGroundView(lo, hi, o.topview_margin_m, o.topview_size_px);
}

GroundView EllipseView(const Collected& c, const PlotOptions& o) {
  const double inf = std::numeric_limits<double>::infinity();
  Vec2 lo(inf, inf), hi(-inf, -inf);
  for (const Fix& f : c.fixes) {
    ExtendBox(f.sample.world, &lo, &hi);
    if (f.has_truth) ExtendBox(f.truth, &lo, &hi);
    // The whole ellipse, unless it is so large that it would hide the rest.
    double a = 0, b = 0, az = 0;
    if (HorizontalEllipse95(f.row->covariance.topLeftCorner<2, 2>(), &a, &b, &az) && a <= o.ellipse_fit_max_m) {
      ExtendBox(f.sample.world + Vec3(a, a, 0), &lo, &hi);
      ExtendBox(f.sample.world - Vec3(a, a, 0), &lo, &hi);
    }
  }
  if (!(lo.x() <= hi.x()))
    for (const auto& s : c.truth) ExtendBox(s.world, &lo, &hi);
  if (!(lo.x() <= hi.x())) lo = hi = Vec2::Zero();
  const double margin = std::max(2.0, 0.05 * std::max(hi.x() - lo.x(), hi.y() - lo.y()));
  return FitGroundView(lo, hi, margin, o.ellipses_size_px);
}

// ---- PNG and text output ---------------------------------------------------------

void WritePng(const std::string& path, const cv::Mat& img, PlotReport* report) {
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", img, bytes, {cv::IMWRITE_PNG_COMPRESSION, 9}))
    throw InputError(path, "PNG encoding failed");
  WriteFileAtomic(path, std::string(bytes.begin(), bytes.end()));
  report->files.push_back(path);
}

// ---- the top view ----------------------------------------------------------------

cv::Mat DrawTopView(const PlotInputs& in, const Collected& c, const PlotOptions& o, std::vector<std::string>* messages) {
  size_t outside = 0;
  const GroundView v = TopView(in, c, o, &outside);
  cv::Mat img(v.size_px, CV_8UC3, plot_colour::kBackground);
  DrawBuildings(img, v, in);
  DrawGrid(img, v);
  std::vector<LegendEntry> legend;
  for (const auto& s : c.gps) DrawPolyline(img, v, s, plot_colour::kGps, 1);
  for (const auto& s : c.gps)
    for (const auto& p : s) Dot(img, v.PixelFromWorld(p.world.x(), p.world.y()), 1.5, plot_colour::kGps);
  for (size_t k = 0; k < c.extra.size(); ++k) {
    const cv::Scalar colour = plot_colour::kExtra[k % 4];
    size_t n = 0;
    for (const auto& s : c.extra[k]) {
      DrawPolyline(img, v, s, colour, 2);
      n += s.size();
    }
    legend.push_back({Count(in.extra_paths[k].name, n), colour, LegendEntry::kLine});
  }
  // The truth under the fused path, thicker, so that both stay visible
  // where they coincide.
  if (!c.truth.empty()) {
    DrawPolyline(img, v, c.truth, plot_colour::kTruth, 4);
    const auto& s = c.truth.front().world;
    const cv::Point2d p = v.PixelFromWorld(s.x(), s.y());
    cv::circle(img, Px(p), int(7 * kShiftScale), plot_colour::kTruth, 2, cv::LINE_AA, kShift);
    Text(img, "start", cv::Point(int(p.x) + 10, int(p.y) - 8), 0.5, plot_colour::kTruth);
  }
  for (const auto& s : c.fused) DrawPolyline(img, v, s, plot_colour::kFused, 2);
  for (const Fix& f : c.fixes) {
    const cv::Point2d p = v.PixelFromWorld(f.sample.world.x(), f.sample.world.y());
    Dot(img, p, 5, cv::Scalar(255, 255, 255));
    Dot(img, p, 4, plot_colour::kFix);
  }
  // Legend: the truth first, then what is compared with it.
  std::vector<LegendEntry> entries;
  entries.push_back({Count("ground truth", c.truth.size()), plot_colour::kTruth, LegendEntry::kLine, 4});
  entries.push_back({Count("fused (source=tracked)", c.fused_rows), plot_colour::kFused, LegendEntry::kLine});
  entries.push_back({Count("global fixes", c.fixes.size()), plot_colour::kFix, LegendEntry::kDot});
  entries.push_back({Count("GPS log", c.gps_points), plot_colour::kGps, LegendEntry::kLine, 1});
  entries.insert(entries.end(), legend.begin(), legend.end());
  if (!in.building_triangles.empty())
    entries.push_back({"buildings (cadastral.obj)", plot_colour::kBuilding, LegendEntry::kDot});
  DrawLegend(img, entries, img.cols - 10, 10);
  DrawNorthArrow(img, {30, 78});
  DrawScaleBar(img, v);
  BoxedText(img, in.flight_id + " top view, " + CrsName(in.crs) + ", metres", cv::Point(60, 24));
  if (outside) {
    const std::string m = std::to_string(outside) + " points more than " + Format("%.0f", o.topview_outlier_m) +
                          " m from the true path are outside the view";
    BoxedText(img, m, cv::Point(60, 48), 0.45);
    if (messages) messages->push_back("top view: " + m);
  }
  return img;
}

// ---- E, N, U over time ---------------------------------------------------------------

struct Axis {
  double lo = 0, hi = 1;
};

cv::Mat DrawEnu(const PlotInputs& in, const Collected& c, const PlotOptions& o) {
  const int W = o.enu_width_px, H = o.enu_height_px;
  cv::Mat img(H, W, CV_8UC3, plot_colour::kBackground);
  const int left = 140, right = 20, top = 60, bottom = 60, gap = 34;
  const int panel_h = (H - top - bottom - 2 * gap) / 3, panel_w = W - left - right;

  // The time axis covers every series.
  Axis t{std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
  auto extend_t = [&](const Segment& s) {
    for (const auto& p : s)
      if (std::isfinite(p.t_s)) t.lo = std::min(t.lo, p.t_s), t.hi = std::max(t.hi, p.t_s);
  };
  extend_t(c.truth);
  for (const auto& s : c.fused) extend_t(s);
  for (const auto& f : c.fixes) extend_t({f.sample});
  for (const auto& s : c.gps) extend_t(s);
  for (const auto& e : c.extra)
    for (const auto& s : e) extend_t(s);
  if (!(t.lo <= t.hi)) t = {0, 1};
  if (t.hi - t.lo < 1e-6) t.hi = t.lo + 1;

  const char* names[3] = {"E (m)", "N (m)", "U (m)"};
  for (int k = 0; k < 3; ++k) {
    // Value range: the truth's, widened by whatever else lies within 50 m of it
    // (a gross fix is clipped at the panel border rather than squashing the rest).
    Axis y{std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
    for (const auto& p : c.truth)
      if (std::isfinite(p.world[k])) y.lo = std::min(y.lo, p.world[k]), y.hi = std::max(y.hi, p.world[k]);
    const bool gate = y.lo <= y.hi;
    const Axis truth_range = y;
    auto extend_gated = [&](const Segment& s) {
      for (const auto& p : s) {
        const double v = p.world[k];
        if (!std::isfinite(v)) continue;
        if (gate && (v < truth_range.lo - 50 || v > truth_range.hi + 50)) continue;
        y.lo = std::min(y.lo, v), y.hi = std::max(y.hi, v);
      }
    };
    for (const auto& s : c.fused) extend_gated(s);
    for (const auto& f : c.fixes) extend_gated({f.sample});
    for (const auto& s : c.gps) extend_gated(s);
    for (const auto& e : c.extra)
      for (const auto& s : e) extend_gated(s);
    if (!(y.lo <= y.hi)) y = {0, 1};
    const double mid = 0.5 * (y.lo + y.hi), half = std::max(1.0, 0.55 * (y.hi - y.lo));
    y = {mid - half, mid + half};

    const cv::Rect panel(left, top + k * (panel_h + gap), panel_w, panel_h);
    cv::rectangle(img, panel, cv::Scalar(255, 255, 255), cv::FILLED);
    auto to_px = [&](double ts, double v) {
      return cv::Point2d(panel.x + (ts - t.lo) / (t.hi - t.lo) * panel.width,
                         panel.y + (y.hi - v) / (y.hi - y.lo) * panel.height);
    };
    // Ticks and grid.
    const double ystep = NiceStep((y.hi - y.lo) / 5);
    for (double v = std::ceil(y.lo / ystep) * ystep; v <= y.hi; v += ystep) {
      const cv::Point2d p = to_px(t.lo, v);
      Line(img, p, {double(panel.x + panel.width), p.y}, plot_colour::kGrid, 1);
      const std::string s = Format(TickFormat(ystep), v);
      Text(img, s, cv::Point(panel.x - 6 - TextSize(s, 0.42).width, int(p.y) + 5), 0.42);
    }
    const double tstep = NiceStep((t.hi - t.lo) / 10);
    for (double ts = std::ceil(t.lo / tstep) * tstep; ts <= t.hi + 1e-9; ts += tstep) {
      const cv::Point2d p = to_px(ts, y.lo);
      Line(img, {p.x, double(panel.y)}, p, plot_colour::kGrid, 1);
      const std::string s = Format(TickFormat(tstep), ts);
      Text(img, s, cv::Point(int(p.x) - TextSize(s, 0.42).width / 2, panel.y + panel.height + 16), 0.42);
    }
    cv::rectangle(img, panel, cv::Scalar(120, 120, 120), 1);
    Text(img, names[k], cv::Point(10, panel.y + panel.height / 2 + 6), 0.6, plot_colour::kText, 1);

    // Series, clipped to the panel.
    cv::Mat roi = img(panel);
    const cv::Point2d off(panel.x, panel.y);
    auto series = [&](const Segment& s, const cv::Scalar& col, int th) {
      for (size_t i = 1; i < s.size(); ++i) {
        const double a = s[i - 1].world[k], b = s[i].world[k];
        if (!std::isfinite(a) || !std::isfinite(b) || !std::isfinite(s[i - 1].t_s) || !std::isfinite(s[i].t_s)) continue;
        Line(roi, to_px(s[i - 1].t_s, a) - off, to_px(s[i].t_s, b) - off, col, th);
      }
    };
    for (const auto& s : c.gps) series(s, plot_colour::kGps, 1);
    for (size_t e = 0; e < c.extra.size(); ++e)
      for (const auto& s : c.extra[e]) series(s, plot_colour::kExtra[e % 4], 2);
    // The fused path's 95% band (+-1.96 sigma of its own covariance) under
    // everything, so a tracker's consistency can be read off: the truth
    // should stay inside it.
    for (const auto& s : c.fused)
      for (double side : {-1.0, 1.0})
        for (size_t i = 1; i < s.size(); ++i) {
          const double a = s[i - 1].world[k] + side * kSigma95 * s[i - 1].sigma_m[k];
          const double b = s[i].world[k] + side * kSigma95 * s[i].sigma_m[k];
          if (!std::isfinite(a) || !std::isfinite(b) || !std::isfinite(s[i - 1].t_s) || !std::isfinite(s[i].t_s))
            continue;
          Line(roi, to_px(s[i - 1].t_s, a) - off, to_px(s[i].t_s, b) - off, plot_colour::kFusedBand, 1);
        }
    series(c.truth, plot_colour::kTruth, 3);
    for (const auto& s : c.fused) series(s, plot_colour::kFused, 2);
    for (const auto& f : c.fixes) {
      if (!std::isfinite(f.sample.t_s) || !std::isfinite(f.sample.world[k])) continue;
      const cv::Point2d p = to_px(f.sample.t_s, f.sample.world[k]) - off;
      const double sd = f.sample.sigma_m[k];
      if (std::isfinite(sd)) {  // 95% error bar
        const cv::Point2d hi = to_px(f.sample.t_s, f.sample.world[k] + kSigma95 * sd) - off;
        const cv::Point2d lo = to_px(f.sample.t_s, f.sample.world[k] - kSigma95 * sd) - off;
        Line(roi, lo, hi, plot_colour::kFix, 1);
        Line(roi, lo - cv::Point2d(3, 0), lo + cv::Point2d(3, 0), plot_colour::kFix, 1);
        Line(roi, hi - cv::Point2d(3, 0), hi + cv::Point2d(3, 0), plot_colour::kFix, 1);
      }
      Dot(roi, p, 3.5, plot_colour::kFix);
    }
  }
  Text(img, "t (s)", cv::Point(left + panel_w / 2 - 20, H - 14), 0.55);
  Text(img, in.flight_id + ": E, N, U over time, " + CrsName(in.crs), cv::Point(left, 22), 0.55);
  // One-row legend under the title.
  struct Item {
    std::string label;
    cv::Scalar colour;
    bool dot;
  };
  std::vector<Item> items = {{"ground truth", plot_colour::kTruth, false},
                             {"fused (tracked)", plot_colour::kFused, false},
                             {"fused +-1.96 sigma", plot_colour::kFusedBand, false},
                             {"global fixes, +-1.96 sigma bars", plot_colour::kFix, true},
                             {"GPS log", plot_colour::kGps, false}};
  for (size_t e = 0; e < in.extra_paths.size(); ++e)
    items.push_back({in.extra_paths[e].name, plot_colour::kExtra[e % 4], false});
  int x = left;
  for (const auto& [label, col, dot] : items) {
    if (dot) Dot(img, {x + 12.0, 44.0}, 4, col);
    else Line(img, {double(x), 44.0}, {x + 24.0, 44.0}, col, 3);
    Text(img, label, cv::Point(x + 30, 49), 0.5);
    x += 30 + TextSize(label).width + 24;
  }
  return img;
}

// ---- the fixes' ellipses ---------------------------------------------------------------

cv::Mat DrawEllipses(const PlotInputs& in, const Collected& c, const PlotOptions& o, std::vector<std::string>* messages) {
  const GroundView v = EllipseView(c, o);
  cv::Mat img(v.size_px, CV_8UC3, plot_colour::kBackground);
  DrawBuildings(img, v, in);
  DrawGrid(img, v);
  DrawPolyline(img, v, c.truth, plot_colour::kTruth, 1);
  size_t with_ellipse = 0, truth_inside = 0, truth_known = 0;
  const bool label_frames = c.fixes.size() <= 80;
  for (const Fix& f : c.fixes) {
    const cv::Point2d p = v.PixelFromWorld(f.sample.world.x(), f.sample.world.y());
    const Eigen::Matrix2d cov = f.row->covariance.topLeftCorner<2, 2>();
    double a = 0, b = 0, az = 0;
    const bool ok = HorizontalEllipse95(cov, &a, &b, &az);
    if (f.has_truth) {
      Line(img, p, v.PixelFromWorld(f.truth.x(), f.truth.y()), cv::Scalar(110, 110, 110), 1);
      if (ok) {
        ++truth_known;
        const Vec2 d(f.truth.x() - f.sample.world.x(), f.truth.y() - f.sample.world.y());
        if (d.dot(cov.inverse() * d) <= kChi2_2dof_95) ++truth_inside;
      }
    }
    if (ok) {
      ++with_ellipse;
      // The ellipse as a polygon in world coordinates through the view, so
      // that no angle convention of cv::ellipse is involved.
      const double azr = az * kPi / 180;
      const Vec2 major(std::sin(azr), std::cos(azr)), minor(std::cos(azr), -std::sin(azr));
      std::vector<cv::Point> poly;
      for (int i = 0; i < 96; ++i) {
        const double th = 2 * kPi * i / 96;
        const Vec2 q = Vec2(f.sample.world.x(), f.sample.world.y()) + a * std::cos(th) * major + b * std::sin(th) * minor;
        poly.push_back(Px(v.PixelFromWorld(q.x(), q.y())));
      }
      cv::polylines(img, poly, true, plot_colour::kEllipse, 2, cv::LINE_AA, kShift);
    } else {
      // No usable covariance: a cross instead of an ellipse.
      Line(img, p + cv::Point2d(-7, -7), p + cv::Point2d(7, 7), plot_colour::kEllipse, 2);
      Line(img, p + cv::Point2d(-7, 7), p + cv::Point2d(7, -7), plot_colour::kEllipse, 2);
    }
  }
  for (const Fix& f : c.fixes) {
    if (f.has_truth) Dot(img, v.PixelFromWorld(f.truth.x(), f.truth.y()), 4, plot_colour::kTruth);
    const cv::Point2d p = v.PixelFromWorld(f.sample.world.x(), f.sample.world.y());
    Dot(img, p, 3.5, plot_colour::kFix);
    if (label_frames) Text(img, std::to_string(f.sample.frame_id), cv::Point(int(p.x) + 6, int(p.y) - 6), 0.4);
  }
  const size_t without = c.fixes.size() - with_ellipse;
  std::vector<LegendEntry> entries = {
      {Count("global fixes", c.fixes.size()) + ", labelled by frame_id", plot_colour::kFix, LegendEntry::kDot},
      {"95% horizontal ellipse (chi2 2 dof = 5.991)", plot_colour::kEllipse, LegendEntry::kEllipse},
      {"true position of the fix's frame", plot_colour::kTruth, LegendEntry::kDot},
      {"ground truth path", plot_colour::kTruth, LegendEntry::kLine, 1}};
  if (truth_known)
    entries.push_back({std::to_string(truth_inside) + " of " + std::to_string(truth_known) +
                           " true positions inside their ellipse",
                       plot_colour::kText, LegendEntry::kNote});
  if (without)
    entries.push_back({std::to_string(without) + " fixes without a valid covariance (crosses)", plot_colour::kText,
                       LegendEntry::kNote});
  if (c.fixes.empty()) entries.push_back({"no global fixes with status ok", plot_colour::kText, LegendEntry::kNote});
  DrawLegend(img, entries, img.cols - 10, 10);
  DrawNorthArrow(img, {30, 78});
  DrawScaleBar(img, v);
  BoxedText(img, in.flight_id + " fixes, " + CrsName(in.crs), cv::Point(60, 24));
  if (without && messages)
    messages->push_back(std::to_string(without) + " global fixes have no finite positive-definite E, N covariance");
  return img;
}

// ---- GeoJSON -------------------------------------------------------------------------------

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (char ch : s) {
    const unsigned char u = static_cast<unsigned char>(ch);
    if (ch == '"' || ch == '\\') out += '\\', out += ch;
    else if (u < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", u);
      out += buf;
    } else out += ch;
  }
  return out + "\"";
}

std::string JsonNumber(double v, const char* fmt = "%.6g") {
  if (!std::isfinite(v)) return "null";
  return Format(fmt, v);
}

std::string Position(const Geodesy& geo, const Vec3& w, bool* ok) {
  const Vec3 llh = geo.Wgs84FromWorld(Vec3(w.x(), w.y(), std::isfinite(w.z()) ? w.z() : 0.0));
  if (!std::isfinite(llh.x()) || !std::isfinite(llh.y())) {
    *ok = false;
    return "";
  }
  // RFC 7946: longitude, latitude. 1e-9 deg is below a millimetre.
  char buf[64];
  std::snprintf(buf, sizeof buf, "[%.9f,%.9f]", llh.y(), llh.x());
  return buf;
}

std::string GeoJson(const PlotInputs& in, const Collected& c, const Geodesy& geo, std::vector<std::string>* messages) {
  std::vector<std::string> features;
  auto line_feature = [&](const std::string& name, const std::vector<Segment>& segs) {
    for (size_t k = 0; k < segs.size(); ++k) {
      std::string coords;
      size_t n = 0;
      for (const auto& s : segs[k]) {
        bool ok = true;
        const std::string p = Position(geo, s.world, &ok);
        if (!ok) continue;
        coords += (n++ ? "," : "") + p;
      }
      if (n < 2) {  // RFC 7946: a LineString has two or more positions
        if (messages) messages->push_back("GeoJSON: path '" + name + "' segment " + std::to_string(k) +
                                          " has fewer than 2 points, left out");
        continue;
      }
      features.push_back("{\"type\":\"Feature\",\"properties\":{\"name\":" + JsonString(name) +
                         ",\"kind\":\"path\",\"segment\":" + std::to_string(k) + ",\"first_frame_id\":" +
                         std::to_string(segs[k].front().frame_id) + ",\"points\":" + std::to_string(n) +
                         "},\"geometry\":{\"type\":\"LineString\",\"coordinates\":[" + coords + "]}}");
    }
  };
  line_feature("truth", {c.truth});
  line_feature("fused", c.fused);
  line_feature("gps", c.gps);
  for (size_t e = 0; e < c.extra.size(); ++e) line_feature(in.extra_paths[e].name, c.extra[e]);
  for (const Fix& f : c.fixes) {
    bool ok = true;
    const std::string p = Position(geo, f.sample.world, &ok);
    if (!ok) continue;
    const Eigen::Matrix4d& cov = f.row->covariance;
    const double se = cov(0, 0) >= 0 ? std::sqrt(cov(0, 0)) : kNaN, sn = cov(1, 1) >= 0 ? std::sqrt(cov(1, 1)) : kNaN;
    features.push_back("{\"type\":\"Feature\",\"properties\":{\"name\":\"fix\",\"kind\":\"fix\",\"frame_id\":" +
                       std::to_string(f.sample.frame_id) + ",\"t_s\":" + JsonNumber(f.sample.t_s, "%.6f") +
                       ",\"status\":" + JsonString(ToString(f.row->status)) + ",\"source\":" +
                       JsonString(ToString(f.row->source)) + ",\"sigma_e_m\":" + JsonNumber(se) +
                       ",\"sigma_n_m\":" + JsonNumber(sn) + ",\"inliers\":" + std::to_string(f.row->inliers) +
                       ",\"cutout\":" + JsonString(f.row->cutout) + ",\"U\":" + JsonNumber(f.sample.world.z(), "%.3f") +
                       "},\"geometry\":{\"type\":\"Point\",\"coordinates\":" + p + "}}");
  }
  std::string out = "{\"type\":\"FeatureCollection\",\"name\":" + JsonString(in.flight_id) +
                    ",\"world_crs\":" + JsonString(in.crs) + ",\"features\":[\n";
  for (size_t i = 0; i < features.size(); ++i) out += features[i] + (i + 1 < features.size() ? ",\n" : "\n");
  return out + "]}\n";
}

double LenientDouble(const std::string& s) {
  if (s.empty()) return kNaN;
  double v = kNaN;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || ptr != s.data() + s.size()) return kNaN;
  return v;
}

}  // namespace

// ---- public ---------------------------------------------------------------------------------

GroundView FitGroundView(Vec2 lo, Vec2 hi, double margin_m, int longer_side_px) {
  for (int k = 0; k < 2; ++k) {
    if (hi[k] - lo[k] < 10) {
      const double mid = 0.5 * (lo[k] + hi[k]);
      lo[k] = mid - 5, hi[k] = mid + 5;
    }
  }
  lo -= Vec2(margin_m, margin_m);
  hi += Vec2(margin_m, margin_m);
  const double w = hi.x() - lo.x(), h = hi.y() - lo.y();
  GroundView v;
  v.px_per_m = longer_side_px / std::max(w, h);
  // Keep pictures from becoming slivers: at least 60% of the longer side.
  const int min_side = static_cast<int>(0.6 * longer_side_px);
  const int wp = std::max(min_side, static_cast<int>(std::lround(w * v.px_per_m)));
  const int hp = std::max(min_side, static_cast<int>(std::lround(h * v.px_per_m)));
  v.size_px = cv::Size(wp, hp);
  // Centre the box in the picture.
  const Vec2 mid = 0.5 * (lo + hi);
  v.e_left_m = mid.x() - 0.5 * wp / v.px_per_m;
  v.n_top_m = mid.y() + 0.5 * hp / v.px_per_m;
  return v;
}

GroundView TopViewMapping(const PlotInputs& in, const PlotOptions& options) {
  return TopView(in, Collect(in, nullptr), options, nullptr);
}

GroundView EllipseViewMapping(const PlotInputs& in, const PlotOptions& options) {
  return EllipseView(Collect(in, nullptr), options);
}

bool HorizontalEllipse95(const Eigen::Matrix2d& cov_en, double* major_m, double* minor_m, double* major_azimuth_deg) {
  if (!cov_en.allFinite()) return false;
  const Eigen::Matrix2d s = 0.5 * (cov_en + cov_en.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(s);
  if (es.info() != Eigen::Success || !(es.eigenvalues()(0) > 0)) return false;
  *major_m = std::sqrt(kChi2_2dof_95 * es.eigenvalues()(1));
  *minor_m = std::sqrt(kChi2_2dof_95 * es.eigenvalues()(0));
  const Eigen::Vector2d d = es.eigenvectors().col(1);  // (E, N) of the major axis
  double az = std::atan2(d.x(), d.y()) * 180 / kPi;  // clockwise from north
  if (az < 0) az += 180;
  if (az >= 180) az -= 180;
  *major_azimuth_deg = az;
  return true;
}

bool InsideAnyTriangle(const Vec2& p, const std::vector<std::array<Vec2, 3>>& triangles) {
  auto side = [](const Vec2& a, const Vec2& b, const Vec2& q) {
    return (b.x() - a.x()) * (q.y() - a.y()) - (b.y() - a.y()) * (q.x() - a.x());
  };
  for (const auto& t : triangles) {
    const double d1 = side(t[0], t[1], p), d2 = side(t[1], t[2], p), d3 = side(t[2], t[0], p);
    const bool has_neg = d1 < 0 || d2 < 0 || d3 < 0, has_pos = d1 > 0 || d2 > 0 || d3 > 0;
    if (!(has_neg && has_pos)) return true;
  }
  return false;
}

int PosesInsideBuildings(const PlotInputs& in) {
  std::map<long long, Vec2> truth_en;
  for (const FrameTruth& t : in.truth) truth_en[t.frame_id] = t.world_from_cam.position.head<2>();
  int inside = 0;
  for (const PoseRecord& r : in.poses) {
    if (r.status != PoseStatus::kOk) continue;
    const auto it = truth_en.find(r.frame_id);
    if (it == truth_en.end()) continue;
    if (InsideAnyTriangle(r.world_from_cam.position.head<2>(), in.building_triangles) &&
        !InsideAnyTriangle(it->second, in.building_triangles))
      ++inside;
  }
  return inside;
}

PlotReport WriteEvaluationPlots(const PlotInputs& in, const std::string& out_dir, const PlotOptions& options) {
  PlotReport report;
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (!fs::is_directory(out_dir)) throw InputError(out_dir, "cannot create the plot directory");
  const Collected c = Collect(in, &report.messages);
  if (in.building_triangles.empty()) report.messages.push_back("no building triangles: footprints not drawn");
  const fs::path dir(out_dir);
  WritePng((dir / (in.flight_id + "_topview.png")).string(), DrawTopView(in, c, options, &report.messages), &report);
  WritePng((dir / (in.flight_id + "_enu.png")).string(), DrawEnu(in, c, options), &report);
  WritePng((dir / (in.flight_id + "_ellipses.png")).string(), DrawEllipses(in, c, options, &report.messages), &report);
  std::unique_ptr<Geodesy> geo;
  try {
    geo = std::make_unique<Geodesy>(in.crs);
  } catch (const InputError& e) {
    report.messages.push_back(std::string("GeoJSON not written: ") + e.what());
  }
  if (geo) {
    const std::string path = (dir / (in.flight_id + "_paths.geojson")).string();
    WriteFileAtomic(path, GeoJson(in, c, *geo, &report.messages));
    report.files.push_back(path);
  }
  return report;
}

std::vector<PoseRecord> ReadPosesForPlots(const std::string& path, std::vector<std::string>* messages) {
  if (!fs::exists(path)) throw InputError(path, "poses file does not exist");
  const CsvTable t = CsvTable::Read(path);
  const int c_id = t.Column("frame_id"), c_status = t.Column("status"), c_source = t.Column("source");
  const int c_e = t.Column("E"), c_n = t.Column("N"), c_u = t.Column("U");
  auto opt = [&](const char* name) { return t.HasColumn(name) ? t.Column(name) : -1; };
  const int c_t = opt("t_s"), c_inl = opt("inliers"), c_cut = opt("cutout"), c_ms = opt("ms");
  const int c_q[4] = {opt("qw"), opt("qx"), opt("qy"), opt("qz")};
  static const char* kCov[10] = {"cov_EE", "cov_EN", "cov_EU", "cov_Eyaw", "cov_NN",
                                 "cov_NU", "cov_Nyaw", "cov_UU", "cov_Uyaw", "cov_yawyaw"};
  static const int kIdx[10][2] = {{0, 0}, {0, 1}, {0, 2}, {0, 3}, {1, 1}, {1, 2}, {1, 3}, {2, 2}, {2, 3}, {3, 3}};
  int c_cov[10];
  for (int k = 0; k < 10; ++k) c_cov[k] = opt(kCov[k]);
  auto cell = [&](size_t r, int c) -> std::string { return c >= 0 ? t.Text(r, c) : std::string(); };

  std::vector<PoseRecord> out;
  size_t nan_cov = 0, skipped = 0;
  for (size_t r = 0; r < t.rows(); ++r) {
    try {
      PoseRecord p;
      p.frame_id = t.Int(r, c_id);
      p.t_s = c_t >= 0 ? LenientDouble(t.Text(r, c_t)) : kNaN;
      const std::string& st = t.Text(r, c_status);
      bool found = false;
      for (int i = 0; i < 8; ++i)
        if (st == ToString(static_cast<PoseStatus>(i))) p.status = static_cast<PoseStatus>(i), found = true;
      if (!found) t.Fail(r, c_status, "unknown status '" + st + "'");
      const std::string& src = t.Text(r, c_source);
      found = false;
      for (int i = 0; i < 3; ++i)
        if (src == ToString(static_cast<PoseSource>(i))) p.source = static_cast<PoseSource>(i), found = true;
      if (!found) t.Fail(r, c_source, "unknown source '" + src + "'");
      p.has_pose = !t.Empty(r, c_e);
      if (p.has_pose) {
        p.world_from_cam.position = Vec3(LenientDouble(t.Text(r, c_e)), LenientDouble(t.Text(r, c_n)),
                                         LenientDouble(t.Text(r, c_u)));
        if (!std::isfinite(p.world_from_cam.position.x()) || !std::isfinite(p.world_from_cam.position.y()))
          t.Fail(r, c_e, "E, N are not finite numbers");
        Eigen::Quaterniond q(LenientDouble(cell(r, c_q[0])), LenientDouble(cell(r, c_q[1])),
                             LenientDouble(cell(r, c_q[2])), LenientDouble(cell(r, c_q[3])));
        if (q.coeffs().allFinite() && q.norm() > 0) p.world_from_cam.world_from_cam = q.normalized().toRotationMatrix();
        bool finite = true;
        for (int k = 0; k < 10; ++k) {
          const double v = LenientDouble(cell(r, c_cov[k]));
          finite = finite && std::isfinite(v);
          p.covariance(kIdx[k][0], kIdx[k][1]) = p.covariance(kIdx[k][1], kIdx[k][0]) = v;
        }
        if (!finite) ++nan_cov;
      }
      if (p.status == PoseStatus::kOk && !p.has_pose) t.Fail(r, c_e, "status ok needs a pose");
      p.inliers = static_cast<int>(std::isfinite(LenientDouble(cell(r, c_inl))) ? LenientDouble(cell(r, c_inl)) : 0);
      p.cutout = cell(r, c_cut);
      p.ms = LenientDouble(cell(r, c_ms));
      out.push_back(std::move(p));
    } catch (const InputError& e) {
      ++skipped;
      if (messages && skipped <= 5) messages->push_back(std::string("row skipped: ") + e.what());
    }
  }
  if (messages && skipped > 5) messages->push_back(path + ": " + std::to_string(skipped) + " rows skipped in all");
  if (messages && nan_cov)
    messages->push_back(path + ": " + std::to_string(nan_cov) + " rows with a pose have empty or NaN covariance cells");
  return out;
}

NamedPath ReadExtraPath(const std::string& name, const std::string& path) {
  if (!fs::exists(path)) throw InputError(path, "extra path file '" + name + "' does not exist");
  const CsvTable t = CsvTable::Read(path);
  const int c_id = t.Column("frame_id"), c_e = t.Column("E"), c_n = t.Column("N");
  const int c_u = t.HasColumn("U") ? t.Column("U") : -1, c_t = t.HasColumn("t_s") ? t.Column("t_s") : -1;
  NamedPath p;
  p.name = name;
  for (size_t r = 0; r < t.rows(); ++r) {
    p.frame_ids.push_back(t.Int(r, c_id));
    p.t_s.push_back(c_t >= 0 ? LenientDouble(t.Text(r, c_t)) : kNaN);
    p.world.emplace_back(LenientDouble(t.Text(r, c_e)), LenientDouble(t.Text(r, c_n)),
                         c_u >= 0 ? LenientDouble(t.Text(r, c_u)) : kNaN);
  }
  return p;
}

std::vector<std::array<Vec2, 3>> ReadBuildingFootprints(const std::string& obj_path,
                                                        std::vector<std::array<Vec2, 2>>* outlines) {
  const Mesh mesh = ReadObj(obj_path);
  std::vector<std::array<Vec2, 3>> out;
  out.reserve(mesh.NumTriangles());
  // Roof edges keyed by their ground end points in millimetres (sorted), with
  // a count; an ordered map keeps the output order deterministic.
  using Key = std::array<long long, 4>;
  std::map<Key, std::pair<int, std::array<Vec2, 2>>> edges;
  auto mm = [](double v) { return static_cast<long long>(std::llround(v * 1000)); };
  for (size_t i = 0; i < mesh.triangles.size(); ++i) {
    const auto& tri = mesh.triangles[i];
    std::array<Vec2, 3> t;
    for (int k = 0; k < 3; ++k) t[k] = mesh.vertices[tri[k]].head<2>();
    // Walls project to slivers of no area: leave them out.
    const double area2 = (t[1] - t[0]).x() * (t[2] - t[0]).y() - (t[1] - t[0]).y() * (t[2] - t[0]).x();
    if (std::abs(area2) <= 1e-6) continue;
    out.push_back(t);
    if (!outlines || !(mesh.TriangleNormal(i).z() > 0.05)) continue;
    for (int k = 0; k < 3; ++k) {
      Vec2 a = t[k], b = t[(k + 1) % 3];
      Key key{mm(a.x()), mm(a.y()), mm(b.x()), mm(b.y())};
      if (std::make_pair(key[0], key[1]) > std::make_pair(key[2], key[3])) {
        std::swap(key[0], key[2]);
        std::swap(key[1], key[3]);
        std::swap(a, b);
      }
      auto& e = edges[key];
      ++e.first;
      e.second = {a, b};
    }
  }
  if (outlines)
    for (const auto& [key, e] : edges)
      if (e.first == 1) outlines->push_back(e.second);
  return out;
}

PlotInputs LoadPlotInputs(const std::string& dataset_dir, const std::string& flight_id, const std::string& poses_path,
                          const std::vector<std::pair<std::string, std::string>>& extra_paths,
                          std::vector<std::string>* messages) {
  auto say = [&](const std::string& m) {
    if (messages) messages->push_back(m);
  };
  PlotInputs in;
  in.flight_id = flight_id;
  // poses.csv and the extra paths first: a missing one is the user's error.
  in.poses = ReadPosesForPlots(poses_path, messages);
  for (const auto& [name, file] : extra_paths) in.extra_paths.push_back(ReadExtraPath(name, file));
  const fs::path ds(dataset_dir);
  try {
    in.crs = ReadDatasetInfo((ds / "dataset.json").string()).crs;
  } catch (const InputError& e) {
    say(std::string(e.what()) + " (assuming EPSG:21781)");
  }
  auto optional = [&](const fs::path& p, const char* what, auto&& read) {
    if (!fs::exists(p)) {
      say(p.string() + ": not found, " + what);
      return;
    }
    try {
      read(p.string());
    } catch (const InputError& e) {
      say(std::string(e.what()) + ", " + what);
    }
  };
  optional(ds / "groundtruth" / "flights" / (flight_id + ".csv"), "no true path",
           [&](const std::string& p) { in.truth = ReadFrameTruth(p); });
  optional(ds / "flights" / flight_id / "frames.csv", "no GPS log",
           [&](const std::string& p) { in.frames = ReadFrames(p); });
  optional(ds / "model" / "cadastral.obj", "no building footprints",
           [&](const std::string& p) { in.building_triangles = ReadBuildingFootprints(p, &in.building_outlines); });
  return in;
}

}  // namespace mavloc
