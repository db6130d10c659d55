// Geodesy: WGS84 <-> the Swiss world CRSs (LV03 EPSG:21781, LV95 EPSG:2056;
// docs/dataset.md#frames-and-conventions), LV03 <-> LV95 through the official
// CHENyx06 grid, and WGS84 <-> ECEF / local East-North-Up frames.
//
// Projected conversions go through PROJ (9.1); ECEF and ENU through
// GeographicLib (2.1), which has no oblique Mercator. See docs/geodesy.md.
//
// How a PROJ operation is chosen (the traps of docs/design.md#geodesy): every
// CrsTransform lists PROJ's candidate operations once, drops any "Ballpark"
// one (a ballpark vertical or datum step is tens to hundreds of metres off)
// and any whose grid is missing, and keeps the best remaining one for every
// point; it never switches operation per point. If nothing acceptable is
// left, the constructor throws InputError naming the candidates and why each
// was refused. The CHENyx06 grids are found through a directory of links
// made at configure time (Debian ships them under other names), overridable
// by the environment variable MAVLOC_PROJ_DIR.
//
// Thread safety: PROJ objects are not thread-safe, so every object below that
// holds one serialises its const methods with an internal mutex: calling them
// from several threads is safe but not parallel. For parallel throughput,
// construct one object per thread. No call allocates after construction.
//
// Per-point failures never throw: a point PROJ cannot transform (non-finite
// input, latitude beyond +-90 deg, ...) comes back as NaN in all three
// components, so per-frame callers check allFinite().
#pragma once

#include <cstddef>
#include <memory>
#include <string>

#include "common/rotation.h"

namespace mavloc {

// The CRSs of docs/dataset.md by their EPSG codes.
inline constexpr const char* kCrsWgs84 = "EPSG:4326";  // lat_deg, lon_deg (+ height_m passed through)
inline constexpr const char* kCrsLv03 = "EPSG:21781";  // CH1903 / LV03: E, N
inline constexpr const char* kCrsLv95 = "EPSG:2056";   // CH1903+ / LV95: E, N

// The directory added first to every PROJ context's search paths: the value
// of MAVLOC_PROJ_DIR if set and non-empty, else the build tree's link
// directory compiled in (empty if none was configured).
std::string ProjGridDirectory();

// One PROJ coordinate operation between two CRSs, chosen once (see above).
// Coordinates are in each CRS's own axis order and units: EPSG:4326 is
// (lat_deg, lon_deg), EPSG:21781 and EPSG:2056 are (E, N); the third
// component is passed through by 2D operations. Also the testing entry
// point for arbitrary CRS pairs (e.g. the refused compound EPSG:21781+5728).
class CrsTransform {
 public:
  // require_grid: refuse an operation that uses no grid file (LV03 <-> LV95
  // without CHENyx06 would be a ~1 m wrong pure shift). Throws InputError
  // (file = the CRS text, or "PROJ") if a CRS is unknown or no acceptable
  // operation exists.
  CrsTransform(const std::string& source_crs, const std::string& target_crs,
               bool require_grid = false);
  ~CrsTransform();
  CrsTransform(CrsTransform&&) noexcept;
  CrsTransform& operator=(CrsTransform&&) noexcept;
  CrsTransform(const CrsTransform&) = delete;
  CrsTransform& operator=(const CrsTransform&) = delete;

  Vec3 Forward(const Vec3& source) const;
  Vec3 Inverse(const Vec3& target) const;
  // In-place batch versions; in and out may be the same array.
  void Forward(const Vec3* source, size_t n, Vec3* target) const;
  void Inverse(const Vec3* target, size_t n, Vec3* source) const;

  const std::string& source_crs() const;
  const std::string& target_crs() const;
  // PROJ's name of the chosen operation, its PROJ pipeline string, its
  // stated accuracy (metres, negative if unknown) and the grid files it uses
  // (resolved paths, ';'-separated, empty if none).
  const std::string& operation_name() const;
  const std::string& operation_definition() const;
  double accuracy_m() const;
  const std::string& grids_used() const;

  // Transforms one representative source point and checks, through
  // proj_trans_get_last_used_operation, that PROJ really ran a non-Ballpark
  // operation and gave a finite result. Throws InputError otherwise. The
  // constructors of Geodesy and SwissGridConverter call it with a Swiss point.
  void CheckWithProbe(const Vec3& source_point) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// WGS84 <-> the world CRS of a dataset. Constructed once per program (it
// opens proj.db), then reused for every point.
class Geodesy {
 public:
  // world_crs: "EPSG:21781" (LV03) or "EPSG:2056" (LV95), case-insensitive.
  // Throws InputError (file = world_crs) for any other CRS or if PROJ fails.
  explicit Geodesy(const std::string& world_crs);

  // (lat_deg, lon_deg, height_m) -> (E, N, U); the height passes through.
  // The 3-parameter datum shift PROJ uses (stated accuracy 1-1.5 m) depends
  // slightly on the height (~1 cm per 650 m), so pass the real one.
  Vec3 WorldFromWgs84(double lat_deg, double lon_deg, double height_m) const;
  // (E, N, U) -> (lat_deg, lon_deg, height_m). The exact inverse of
  // WorldFromWgs84 (round trip to micrometres); PROJ's own inverse pipeline
  // differs from it by ~1.3 mm (see geodesy.cpp). Three PROJ calls.
  Vec3 Wgs84FromWorld(const Vec3& world) const;

  // Batch versions, n points; out has room for n.
  void WorldFromWgs84(const double* lat_deg, const double* lon_deg, const double* height_m,
                      size_t n, Vec3* world_out) const;
  void Wgs84FromWorld(const Vec3* world, size_t n, Vec3* lat_lon_h_out) const;

  // The canonical CRS ("EPSG:21781" or "EPSG:2056").
  const std::string& world_crs() const { return transform_.target_crs(); }
  // The underlying WGS84 -> world operation (name, accuracy, ...).
  const CrsTransform& transform() const { return transform_; }

 private:
  CrsTransform transform_;
};

// LV03 (E, N) <-> LV95 (E, N) through the CHENyx06 grid (swisstopo's
// FINELTRA equivalent, stated accuracy 0.2 m in PROJ's database; up to
// ~1.6 m away from the pure 2000000 / 1000000 shift). Throws InputError at
// construction if the grid cannot be found: it never falls back to the shift.
// Heights pass through.
class SwissGridConverter {
 public:
  SwissGridConverter();

  Vec3 Lv95FromLv03(const Vec3& lv03) const;
  Vec3 Lv03FromLv95(const Vec3& lv95) const;
  void Lv95FromLv03(const Vec3* lv03, size_t n, Vec3* lv95_out) const;
  void Lv03FromLv95(const Vec3* lv95, size_t n, Vec3* lv03_out) const;

  const CrsTransform& transform() const { return transform_; }

 private:
  CrsTransform transform_;  // EPSG:21781 -> EPSG:2056
};

// ---- ECEF and local East-North-Up (GeographicLib, WGS84 ellipsoid) --------

// (lat_deg, lon_deg, height_m) <-> Earth-centred, Earth-fixed (X, Y, Z).
Vec3 EcefFromWgs84(double lat_deg, double lon_deg, double height_m);
Vec3 Wgs84FromEcef(const Vec3& ecef);  // returns (lat_deg, lon_deg, height_m)

// A local tangent frame (x East, y North, z Up) at a WGS84 origin; exact (no
// flat-Earth approximation): points go through ECEF. Thread-safe (no state
// but the origin).
class LocalEnuFrame {
 public:
  LocalEnuFrame(double lat0_deg, double lon0_deg, double height0_m);

  Vec3 EnuFromWgs84(double lat_deg, double lon_deg, double height_m) const;
  Vec3 Wgs84FromEnu(const Vec3& enu) const;  // returns (lat_deg, lon_deg, height_m)
  Vec3 EnuFromEcef(const Vec3& ecef) const;
  Vec3 EcefFromEnu(const Vec3& enu) const;

  const Vec3& origin_ecef() const { return origin_ecef_; }
  // Columns: East, North, Up unit vectors in ECEF.
  const Mat3& ecef_from_enu() const { return ecef_from_enu_; }

 private:
  Vec3 origin_ecef_;
  Mat3 ecef_from_enu_;
};

}  // namespace mavloc
