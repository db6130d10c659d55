// mavloc-geo: converts points between WGS84, LV03 (EPSG:21781) and LV95
// (EPSG:2056) with common/geodesy.h, from the command line or as CSV on
// stdin. Exit codes: 0 done, 1 bad input or PROJ failure, 2 bad usage.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <iterator>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "common/csv.h"
#include "common/error.h"
#include "common/geodesy.h"
#include "common/swiss_area.h"

namespace {

using mavloc::Vec3;

constexpr const char* kUsage =
    "usage: mavloc-geo --from <crs> --to <crs> [A B [H]]\n"
    "  crs: wgs84 (EPSG:4326), lv03 (EPSG:21781) or lv95 (EPSG:2056)\n"
    "  With A B [H] on the command line: converts one point and prints\n"
    "  'A B H' in the target CRS (H defaults to 0).\n"
    "  Without them: reads CSV with a header row on stdin and writes CSV with\n"
    "  a header row on stdout. Column names:\n"
    "    wgs84: lat, lon (degrees), optional h (metres)\n"
    "    lv03, lv95: E, N (metres), optional U (metres)\n"
    "  The coordinate columns are replaced in place by the target's (h <-> U),\n"
    "  any other column is copied unchanged; an empty height stays empty.\n"
    "  Heights pass through unchanged (no geoid model). WGS84 <-> LV03/LV95 use\n"
    "  PROJ's datum shift (stated accuracy 1-1.5 m); LV03 <-> LV95 uses the\n"
    "  CHENyx06 grid. Output: degrees with 10 decimals, metres with 4.\n"
    "  Points outside the LV03/LV95 area (WGS84 lat 45.82..47.81, lon 5.96..10.49)\n"
    "  are refused (exit 1), naming the argument or the CSV row.\n"
    "  examples:\n"
    "    mavloc-geo --from wgs84 --to lv03 47.376645 8.548712 0\n"
    "    printf 'lat,lon,h\\n47.376645,8.548712,0\\n' | mavloc-geo --from wgs84 --to lv95\n";

enum class Crs { kWgs84, kLv03, kLv95 };

struct UsageError {
  std::string message;
};

std::optional<Crs> ParseCrs(const std::string& s) {
  if (s == "wgs84" || s == "WGS84" || s == "EPSG:4326") return Crs::kWgs84;
  if (s == "lv03" || s == "LV03" || s == "EPSG:21781") return Crs::kLv03;
  if (s == "lv95" || s == "LV95" || s == "EPSG:2056") return Crs::kLv95;
  return std::nullopt;
}

const char* EpsgOf(Crs c) {
  switch (c) {
    case Crs::kWgs84: return mavloc::kCrsWgs84;
    case Crs::kLv03: return mavloc::kCrsLv03;
    case Crs::kLv95: return mavloc::kCrsLv95;
  }
  return "";
}

// Column names of the two horizontal coordinates and the height.
struct Columns {
  const char* a;
  const char* b;
  const char* h;
};
Columns ColumnsOf(Crs c) {
  return c == Crs::kWgs84 ? Columns{"lat", "lon", "h"} : Columns{"E", "N", "U"};
}

std::optional<double> ParseNumber(const std::string& s) {
  if (s.empty()) return std::nullopt;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (end != s.c_str() + s.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

// Checks that a WGS84 point is in range and in the Swiss area; the problem or "".
std::string Wgs84Problem(const Vec3& p, int* bad_component) {
  if (std::abs(p[0]) > 90.0) {
    *bad_component = 0;
    return "latitude must be within [-90, 90] degrees";
  }
  if (std::abs(p[1]) > 180.0) {
    *bad_component = 1;
    return "longitude must be within [-180, 180] degrees";
  }
  if (!mavloc::kSwissGridArea.ContainsLat(p[0])) {
    *bad_component = 0;
    return "latitude " + mavloc::FormatDouble(p[0]) + " is " + mavloc::kSwissGridArea.OutsideText();
  }
  if (!mavloc::kSwissGridArea.ContainsLon(p[1])) {
    *bad_component = 1;
    return "longitude " + mavloc::FormatDouble(p[1]) + " is " + mavloc::kSwissGridArea.OutsideText();
  }
  return "";
}

// One conversion, set up once for all points.
class Converter {
 public:
  Converter(Crs from, Crs to) : from_(from), to_(to) {
    // A grid point is checked through its WGS84 position.
    if (from != Crs::kWgs84) area_ = std::make_unique<mavloc::Geodesy>(EpsgOf(from));
    if (from == to) return;
    if (from == Crs::kWgs84) {
      geodesy_ = std::make_unique<mavloc::Geodesy>(EpsgOf(to));
    } else if (to == Crs::kWgs84) {
      geodesy_ = std::make_unique<mavloc::Geodesy>(EpsgOf(from));
    } else {
      swiss_ = std::make_unique<mavloc::SwissGridConverter>();
    }
  }

  // The problem of a source point ("" if none); *bad_component: 0 or 1.
  std::string RangeProblem(const Vec3& p, int* bad_component) const {
    if (!area_) return Wgs84Problem(p, bad_component);
    const Vec3 llh = area_->Wgs84FromWorld(p);
    int unused = 0;
    if (!llh.allFinite() || !Wgs84Problem(llh, &unused).empty()) {
      *bad_component = llh.allFinite() && mavloc::kSwissGridArea.ContainsLat(llh[0]) ? 0 : 1;
      return "the point (WGS84 " + mavloc::FormatFixed(llh[0], 4) + ", " + mavloc::FormatFixed(llh[1], 4) + ") is " +
             mavloc::kSwissGridArea.OutsideText();
    }
    return "";
  }

  Vec3 Convert(const Vec3& p) const {
    if (from_ == to_) return p;
    if (from_ == Crs::kWgs84) return geodesy_->WorldFromWgs84(p[0], p[1], p[2]);
    if (to_ == Crs::kWgs84) return geodesy_->Wgs84FromWorld(p);
    return from_ == Crs::kLv03 ? swiss_->Lv95FromLv03(p) : swiss_->Lv03FromLv95(p);
  }

 private:
  Crs from_, to_;
  std::unique_ptr<mavloc::Geodesy> geodesy_;
  std::unique_ptr<mavloc::SwissGridConverter> swiss_;
  std::unique_ptr<mavloc::Geodesy> area_;
};

std::string FormatA(Crs c, double v) { return mavloc::FormatFixed(v, c == Crs::kWgs84 ? 10 : 4); }

int ConvertArgs(const Converter& conv, Crs to, const std::vector<std::string>& values) {
  Vec3 p(0, 0, 0);
  for (size_t i = 0; i < values.size(); ++i) {
    const std::optional<double> v = ParseNumber(values[i]);
    if (!v) {
      std::cerr << "mavloc-geo: argument " << i + 1 << " '" << values[i] << "' is not a finite number\n";
      return 1;
    }
    p[static_cast<int>(i)] = *v;
  }
  int bad = 0;
  const std::string problem = conv.RangeProblem(p, &bad);
  if (!problem.empty()) {
    std::cerr << "mavloc-geo: argument " << bad + 1 << " '" << values[bad] << "': " << problem << "\n";
    return 1;
  }
  const Vec3 q = conv.Convert(p);
  if (!q.allFinite()) {
    std::cerr << "mavloc-geo: PROJ cannot transform this point\n";
    return 1;
  }
  std::cout << FormatA(to, q[0]) << ' ' << FormatA(to, q[1]) << ' ' << mavloc::FormatFixed(q[2], 4)
            << '\n';
  return 0;
}

int ConvertCsv(const Converter& conv, Crs from, Crs to) {
  const std::string text((std::istreambuf_iterator<char>(std::cin)), std::istreambuf_iterator<char>());
  const mavloc::CsvTable table = mavloc::CsvTable::Parse(text, "stdin");
  const Columns in = ColumnsOf(from), out = ColumnsOf(to);
  const int col_a = table.Column(in.a), col_b = table.Column(in.b);
  const int col_h = table.HasColumn(in.h) ? table.Column(in.h) : -1;

  std::vector<std::string> header = table.header();
  header[col_a] = out.a;
  header[col_b] = out.b;
  if (col_h >= 0) header[col_h] = out.h;
  for (size_t i = 0; i < header.size(); ++i) {
    // A pass-through column named like a target column would be ambiguous.
    if (static_cast<int>(i) != col_a && static_cast<int>(i) != col_b && static_cast<int>(i) != col_h &&
        (header[i] == out.a || header[i] == out.b || header[i] == out.h)) {
      throw mavloc::InputError("stdin", 1, static_cast<int>(i) + 1,
                               "column '" + header[i] + "' clashes with an output coordinate column");
    }
  }

  // Convert everything first: a bad row stops the run before any output.
  std::vector<std::vector<std::string>> rows(table.rows());
  for (size_t r = 0; r < table.rows(); ++r) {
    const std::optional<double> h = col_h >= 0 ? table.OptionalDouble(r, col_h) : std::nullopt;
    const Vec3 p(table.Double(r, col_a), table.Double(r, col_b), h.value_or(0.0));
    int bad = 0;
    const std::string problem = conv.RangeProblem(p, &bad);
    if (!problem.empty()) table.Fail(r, bad == 0 ? col_a : col_b, problem);
    const Vec3 q = conv.Convert(p);
    if (!q.allFinite()) throw mavloc::InputError("stdin", table.LineOf(r), 0, "PROJ cannot transform this point");
    std::vector<std::string>& row = rows[r];
    for (size_t c = 0; c < header.size(); ++c) row.push_back(table.Text(r, static_cast<int>(c)));
    row[col_a] = FormatA(to, q[0]);
    row[col_b] = FormatA(to, q[1]);
    if (col_h >= 0) row[col_h] = mavloc::FormatOptional(h ? std::optional<double>(q[2]) : std::nullopt, 4);
  }
  std::ostringstream os;
  for (size_t c = 0; c < header.size(); ++c) os << (c ? "," : "") << header[c];
  os << '\n';
  for (const auto& row : rows) {
    for (size_t c = 0; c < row.size(); ++c) os << (c ? "," : "") << row[c];
    os << '\n';
  }
  std::cout << os.str();
  std::cout.flush();
  return std::cout ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  std::optional<Crs> from, to;
  std::vector<std::string> values;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string arg = argv[i];
      if (arg == "--help" || arg == "-h") {
        std::cout << kUsage;
        return 0;
      }
      if (arg == "--from" || arg == "--to") {
        if (i + 1 >= argc) throw UsageError{arg + " needs a value"};
        const std::string value = argv[++i];
        const std::optional<Crs> c = ParseCrs(value);
        if (!c) throw UsageError{"unknown CRS '" + value + "' for " + arg + " (wgs84, lv03, lv95)"};
        (arg == "--from" ? from : to) = c;
      } else if (ParseNumber(arg)) {
        values.push_back(arg);
      } else if (arg.size() > 1 && arg[0] == '-') {
        throw UsageError{"unknown option '" + arg + "'"};
      } else {
        values.push_back(arg);  // reported as "not a number" below, with its position
      }
    }
    if (!from || !to) throw UsageError{"--from and --to are required"};
    if (!values.empty() && values.size() != 2 && values.size() != 3)
      throw UsageError{"give 2 or 3 coordinates (A B [H]), got " + std::to_string(values.size())};
  } catch (const UsageError& e) {
    std::cerr << "mavloc-geo: " << e.message << "\n" << kUsage;
    return 2;
  }

  try {
    const Converter conv(*from, *to);
    if (!values.empty()) return ConvertArgs(conv, *to, values);
    return ConvertCsv(conv, *from, *to);
  } catch (const std::exception& e) {
    std::cerr << "mavloc-geo: " << e.what() << "\n";
    return 1;
  }
}
