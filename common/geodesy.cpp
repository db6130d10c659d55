#include "common/geodesy.h"

#include <proj.h>

#include <GeographicLib/Geocentric.hpp>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <mutex>
#include <vector>

#include "common/error.h"

#ifndef MAVLOC_PROJ_GRID_DIR
#define MAVLOC_PROJ_GRID_DIR ""
#endif

namespace mavloc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string Upper(std::string s) {
  for (char& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return s;
}

std::string Trim(const std::string& s) {
  size_t b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  size_t e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

bool ContainsBallpark(const std::string& name) {
  return Upper(name).find("BALLPARK") != std::string::npos;
}

std::string ContextError(PJ_CONTEXT* ctx) {
  const int err = proj_context_errno(ctx);
  if (err == 0) return "no detail from PROJ";
  const char* text = proj_context_errno_string(ctx, err);
  return text ? std::string(text) : "PROJ error " + std::to_string(err);
}

// Splits PROJ's search path string (':' separated here, ';' on Windows).
std::vector<std::string> SplitPaths(const char* joined) {
  std::vector<std::string> out;
  if (!joined) return out;
#ifdef _WIN32
  const char sep = ';';
#else
  const char sep = ':';
#endif
  std::string cur;
  for (const char* p = joined; *p; ++p) {
    if (*p == sep) {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else {
      cur.push_back(*p);
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

// Our grid-link directory first, then PROJ's own defaults (which hold
// proj.db and honour PROJ_DATA): setting search paths replaces them all.
void SetSearchPaths(PJ_CONTEXT* ctx) {
  std::vector<std::string> paths;
  const std::string ours = ProjGridDirectory();
  if (!ours.empty()) paths.push_back(ours);
  for (const std::string& p : SplitPaths(proj_info().searchpath)) {
    if (std::find(paths.begin(), paths.end(), p) == paths.end()) paths.push_back(p);
  }
  std::vector<const char*> c_paths;
  for (const std::string& p : paths) c_paths.push_back(p.c_str());
  proj_context_set_search_paths(ctx, static_cast<int>(c_paths.size()), c_paths.data());
}

// PROJ marks failed points with HUGE_VAL; callers get NaN in all components.
void Sanitise(Vec3* v) {
  if (!std::isfinite((*v)[0]) || !std::isfinite((*v)[1]) || !std::isfinite((*v)[2])) {
    *v = Vec3(kNaN, kNaN, kNaN);
  }
}

// RAII owners of PROJ handles.
struct PjDeleter {
  void operator()(PJ* p) const { proj_destroy(p); }
};
using PjPtr = std::unique_ptr<PJ, PjDeleter>;

}  // namespace

std::string ProjGridDirectory() {
  const char* env = std::getenv("MAVLOC_PROJ_DIR");
  if (env && *env) return env;
  return MAVLOC_PROJ_GRID_DIR;
}

struct CrsTransform::Impl {
  PJ_CONTEXT* ctx = nullptr;
  PJ* op = nullptr;  // the chosen operation, owned
  std::string source_crs, target_crs;
  std::string name, definition, grids;
  double accuracy_m = -1;
  mutable std::mutex mutex;  // PROJ objects are not thread-safe

  ~Impl() {
    if (op) proj_destroy(op);
    if (ctx) proj_context_destroy(ctx);
  }

  void Run(PJ_DIRECTION dir, const Vec3* in, size_t n, Vec3* out) const {
    if (n == 0) return;
    if (out != in) std::copy(in, in + n, out);
    std::lock_guard<std::mutex> lock(mutex);
    constexpr size_t kStride = sizeof(Vec3);
    static_assert(sizeof(Vec3) == 3 * sizeof(double), "Vec3 must be 3 packed doubles");
    double* base = out[0].data();
    proj_trans_generic(op, dir, base, kStride, n, base + 1, kStride, n, base + 2, kStride, n,
                       nullptr, 0, 0);
    for (size_t i = 0; i < n; ++i) Sanitise(&out[i]);
  }
};

CrsTransform::CrsTransform(const std::string& source_crs, const std::string& target_crs,
                           bool require_grid)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.source_crs = Trim(source_crs);
  m.target_crs = Trim(target_crs);
  m.ctx = proj_context_create();
  if (!m.ctx) throw InputError("PROJ", "cannot create a PROJ context");
  proj_log_level(m.ctx, PJ_LOG_NONE);  // errors are reported by exceptions instead
  SetSearchPaths(m.ctx);

  auto make_crs = [&](const std::string& text) {
    PjPtr crs(proj_create(m.ctx, text.c_str()));
    if (!crs) {
      throw InputError(text, "PROJ does not know this CRS (" + ContextError(m.ctx) + ")");
    }
    if (!proj_is_crs(crs.get())) throw InputError(text, "is not a coordinate reference system");
    return crs;
  };
  PjPtr src = make_crs(m.source_crs);
  PjPtr dst = make_crs(m.target_crs);

  PJ_OPERATION_FACTORY_CONTEXT* factory = proj_create_operation_factory_context(m.ctx, nullptr);
  if (!factory) throw InputError("PROJ", "cannot create an operation factory: " + ContextError(m.ctx));
  // Same selection as proj_create_crs_to_crs: operations whose area of use
  // intersects the CRSs', sorted best first, with missing grids ranked last.
  proj_operation_factory_context_set_spatial_criterion(
      m.ctx, factory, PROJ_SPATIAL_CRITERION_PARTIAL_INTERSECTION);
  proj_operation_factory_context_set_grid_availability_use(
      m.ctx, factory, PROJ_GRID_AVAILABILITY_USED_FOR_SORTING);
  PJ_OBJ_LIST* ops = proj_create_operations(m.ctx, src.get(), dst.get(), factory);
  proj_operation_factory_context_destroy(factory);
  if (!ops) {
    throw InputError("PROJ", "no operation from " + m.source_crs + " to " + m.target_crs + ": " +
                                 ContextError(m.ctx));
  }

  std::string refused;  // why each candidate was refused, for the message
  const int count = proj_list_get_count(ops);
  for (int i = 0; i < count && !m.op; ++i) {
    PjPtr cand(proj_list_get(m.ctx, ops, i));
    if (!cand) continue;
    const char* cname = proj_get_name(cand.get());
    const std::string name = cname ? cname : "(unnamed)";
    std::string why;
    const int grid_count = proj_coordoperation_get_grid_used_count(m.ctx, cand.get());
    if (ContainsBallpark(name) || proj_coordoperation_has_ballpark_transformation(m.ctx, cand.get())) {
      why = "Ballpark operation (can be metres to hundreds of metres off)";
    } else if (!proj_coordoperation_is_instantiable(m.ctx, cand.get())) {
      why = "grid not found:";
      for (int g = 0; g < grid_count; ++g) {
        const char* short_name = nullptr;
        int available = 0;
        proj_coordoperation_get_grid_used(m.ctx, cand.get(), g, &short_name, nullptr, nullptr,
                                          nullptr, nullptr, nullptr, &available);
        if (!available && short_name) why += std::string(" ") + short_name;
      }
    } else if (require_grid && grid_count == 0) {
      why = "uses no grid (a grid-based operation is required)";
    }
    if (!why.empty()) {
      refused += "\n  refused '" + name + "': " + why;
      continue;
    }
    m.op = cand.release();
    m.name = name;
  }
  proj_list_destroy(ops);
  if (!m.op) {
    std::string hint;
    if (refused.find("grid not found") != std::string::npos) {
      hint = "\n  (grids are looked up in '" + ProjGridDirectory() +
             "' (set MAVLOC_PROJ_DIR to override), then in PROJ's data directories)";
    }
    throw InputError("PROJ", "no acceptable operation from " + m.source_crs + " to " +
                                 m.target_crs + (count == 0 ? " (PROJ found none)" : "") +
                                 refused + hint);
  }

  m.accuracy_m = proj_coordoperation_get_accuracy(m.ctx, m.op);
  if (const char* def = proj_as_proj_string(m.ctx, m.op, PJ_PROJ_5, nullptr)) m.definition = def;
  const int grid_count = proj_coordoperation_get_grid_used_count(m.ctx, m.op);
  for (int g = 0; g < grid_count; ++g) {
    const char* full_name = nullptr;
    const char* short_name = nullptr;
    proj_coordoperation_get_grid_used(m.ctx, m.op, g, &short_name, &full_name, nullptr, nullptr,
                                      nullptr, nullptr, nullptr);
    if (!m.grids.empty()) m.grids += ';';
    m.grids += (full_name && *full_name) ? full_name : (short_name ? short_name : "");
  }
}

CrsTransform::~CrsTransform() = default;
CrsTransform::CrsTransform(CrsTransform&&) noexcept = default;
CrsTransform& CrsTransform::operator=(CrsTransform&&) noexcept = default;

Vec3 CrsTransform::Forward(const Vec3& source) const {
  Vec3 out;
  impl_->Run(PJ_FWD, &source, 1, &out);
  return out;
}
Vec3 CrsTransform::Inverse(const Vec3& target) const {
  Vec3 out;
  impl_->Run(PJ_INV, &target, 1, &out);
  return out;
}
void CrsTransform::Forward(const Vec3* source, size_t n, Vec3* target) const {
  impl_->Run(PJ_FWD, source, n, target);
}
void CrsTransform::Inverse(const Vec3* target, size_t n, Vec3* source) const {
  impl_->Run(PJ_INV, target, n, source);
}

const std::string& CrsTransform::source_crs() const { return impl_->source_crs; }
const std::string& CrsTransform::target_crs() const { return impl_->target_crs; }
const std::string& CrsTransform::operation_name() const { return impl_->name; }
const std::string& CrsTransform::operation_definition() const { return impl_->definition; }
double CrsTransform::accuracy_m() const { return impl_->accuracy_m; }
const std::string& CrsTransform::grids_used() const { return impl_->grids; }

void CrsTransform::CheckWithProbe(const Vec3& source_point) const {
  Impl& m = *impl_;
  std::lock_guard<std::mutex> lock(m.mutex);
  PJ_COORD c = proj_coord(source_point[0], source_point[1], source_point[2], 0);
  PJ_COORD r = proj_trans(m.op, PJ_FWD, c);
  std::string used = m.name;
  if (PJ* last = proj_trans_get_last_used_operation(m.op)) {
    if (const char* n = proj_get_name(last)) used = n;
    proj_destroy(last);
  }
  if (ContainsBallpark(used)) {
    throw InputError("PROJ", "refusing Ballpark operation '" + used + "' from " + m.source_crs +
                                 " to " + m.target_crs);
  }
  if (!std::isfinite(r.xyz.x) || !std::isfinite(r.xyz.y) || r.xyz.x == HUGE_VAL) {
    throw InputError("PROJ", "operation '" + used + "' fails on a representative point: " +
                                 ContextError(m.ctx));
  }
}

// ---- Geodesy ---------------------------------------------------------------

namespace {
std::string CanonicalWorldCrs(const std::string& world_crs) {
  const std::string c = Upper(Trim(world_crs));
  if (c == kCrsLv03 || c == kCrsLv95) return c;
  throw InputError(world_crs.empty() ? std::string("(empty CRS)") : world_crs,
                   "unsupported world CRS; mavloc supports EPSG:21781 (CH1903 / LV03) and "
                   "EPSG:2056 (CH1903+ / LV95)");
}
}  // namespace

Geodesy::Geodesy(const std::string& world_crs)
    : transform_(kCrsWgs84, CanonicalWorldCrs(world_crs)) {
  transform_.CheckWithProbe(Vec3(46.95108, 7.43863, 550.0));  // Bern
}

Vec3 Geodesy::WorldFromWgs84(double lat_deg, double lon_deg, double height_m) const {
  return transform_.Forward(Vec3(lat_deg, lon_deg, height_m));
}

// PROJ's inverse of the WGS84 -> LV03/LV95 pipeline is not the exact inverse
// of its forward: the Helmert step keeps the height aside (push/pop v_3), and
// on the way back the world height is used as a Bessel ellipsoidal height
// instead of the WGS84 one, a ~1.3 mm horizontal round-trip error everywhere
// in Switzerland. The forward direction defines the conversion, so we refine
// PROJ's inverse by fixed-point steps llh += inv(world) - inv(fwd(llh)): the
// error shrinks by the tiny relative Jacobian mismatch (~1e-6) per step, and
// one step leaves micrometres.
Vec3 Geodesy::Wgs84FromWorld(const Vec3& world) const {
  const Vec3 llh0 = transform_.Inverse(world);
  if (!llh0.allFinite()) return llh0;
  const Vec3 world1 = transform_.Forward(llh0);
  const Vec3 llh1 = transform_.Inverse(world1);
  if (!world1.allFinite() || !llh1.allFinite()) return llh0;
  return llh0 + (llh0 - llh1);
}

void Geodesy::WorldFromWgs84(const double* lat_deg, const double* lon_deg, const double* height_m,
                             size_t n, Vec3* world_out) const {
  for (size_t i = 0; i < n; ++i) world_out[i] = Vec3(lat_deg[i], lon_deg[i], height_m[i]);
  transform_.Forward(world_out, n, world_out);
}

void Geodesy::Wgs84FromWorld(const Vec3* world, size_t n, Vec3* lat_lon_h_out) const {
  // Point by point: the refinement needs two more PROJ calls per point, and
  // this keeps the batch free of scratch buffers (no allocation).
  for (size_t i = 0; i < n; ++i) lat_lon_h_out[i] = Wgs84FromWorld(world[i]);
}

// ---- SwissGridConverter ----------------------------------------------------

SwissGridConverter::SwissGridConverter() : transform_(kCrsLv03, kCrsLv95, /*require_grid=*/true) {
  if (transform_.operation_definition().find("hgridshift") == std::string::npos ||
      Upper(transform_.grids_used()).find("CHENYX06") == std::string::npos) {
    throw InputError("PROJ", "LV03 -> LV95 operation '" + transform_.operation_name() +
                                 "' does not use the CHENyx06 grid (definition: " +
                                 transform_.operation_definition() + ")");
  }
  transform_.CheckWithProbe(Vec3(600000.0, 200000.0, 0.0));
}

Vec3 SwissGridConverter::Lv95FromLv03(const Vec3& lv03) const { return transform_.Forward(lv03); }
Vec3 SwissGridConverter::Lv03FromLv95(const Vec3& lv95) const { return transform_.Inverse(lv95); }
void SwissGridConverter::Lv95FromLv03(const Vec3* lv03, size_t n, Vec3* lv95_out) const {
  transform_.Forward(lv03, n, lv95_out);
}
void SwissGridConverter::Lv03FromLv95(const Vec3* lv95, size_t n, Vec3* lv03_out) const {
  transform_.Inverse(lv95, n, lv03_out);
}

// ---- ECEF and ENU ------------------------------------------------------------

Vec3 EcefFromWgs84(double lat_deg, double lon_deg, double height_m) {
  Vec3 ecef;
  GeographicLib::Geocentric::WGS84().Forward(lat_deg, lon_deg, height_m, ecef[0], ecef[1], ecef[2]);
  return ecef;
}

Vec3 Wgs84FromEcef(const Vec3& ecef) {
  Vec3 llh;
  GeographicLib::Geocentric::WGS84().Reverse(ecef[0], ecef[1], ecef[2], llh[0], llh[1], llh[2]);
  return llh;
}

LocalEnuFrame::LocalEnuFrame(double lat0_deg, double lon0_deg, double height0_m) {
  if (!std::isfinite(lat0_deg) || !std::isfinite(lon0_deg) || !std::isfinite(height0_m) ||
      std::abs(lat0_deg) > 90.0) {
    throw InputError("ENU origin", "origin must be finite with |lat| <= 90 deg");
  }
  // GeographicLib returns the rotation from local ENU to ECEF, row-major.
  std::vector<double> rot(9);
  GeographicLib::Geocentric::WGS84().Forward(lat0_deg, lon0_deg, height0_m, origin_ecef_[0],
                                             origin_ecef_[1], origin_ecef_[2], rot);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) ecef_from_enu_(r, c) = rot[3 * r + c];
}

Vec3 LocalEnuFrame::EnuFromEcef(const Vec3& ecef) const {
  return ecef_from_enu_.transpose() * (ecef - origin_ecef_);
}
Vec3 LocalEnuFrame::EcefFromEnu(const Vec3& enu) const { return origin_ecef_ + ecef_from_enu_ * enu; }
Vec3 LocalEnuFrame::EnuFromWgs84(double lat_deg, double lon_deg, double height_m) const {
  return EnuFromEcef(EcefFromWgs84(lat_deg, lon_deg, height_m));
}
Vec3 LocalEnuFrame::Wgs84FromEnu(const Vec3& enu) const { return Wgs84FromEcef(EcefFromEnu(enu)); }

}  // namespace mavloc
