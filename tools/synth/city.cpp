#include "tools/synth/city.h"

#include <algorithm>
#include <cmath>

#include "tools/synth/rng.h"

namespace mavloc::synth {

// ---- terrain -----------------------------------------------------------------
Terrain::Terrain(double a0, double b0, double spacing_m, int nodes_a, int nodes_b, std::vector<double> heights)
    : a0_(a0), b0_(b0), spacing_(spacing_m), na_(nodes_a), nb_(nodes_b), h_(std::move(heights)) {}

double Terrain::HeightLocal(double a, double b) const {
  // Same split as the mesh: each cell is cut along its (i,j)-(i+1,j+1) diagonal.
  double x = (a - a0_) / spacing_, y = (b - b0_) / spacing_;
  x = std::clamp(x, 0.0, na_ - 1.000001);
  y = std::clamp(y, 0.0, nb_ - 1.000001);
  const int i = static_cast<int>(x), j = static_cast<int>(y);
  const double fx = x - i, fy = y - j;
  const double h00 = NodeHeight(i, j), h10 = NodeHeight(i + 1, j), h01 = NodeHeight(i, j + 1),
               h11 = NodeHeight(i + 1, j + 1);
  if (fx >= fy) return h00 + fx * (h10 - h00) + fy * (h11 - h10);
  return h00 + fy * (h01 - h00) + fx * (h11 - h01);
}

// ---- city ---------------------------------------------------------------------
namespace {

// Axis-aligned-in-its-own-frame box: centre, unit axes ex, ey (ez = ex x ey),
// half extents. Twelve outward-facing triangles.
void AddBox(Mesh* m, const Vec3& c, const Vec3& ex, const Vec3& ey, const Vec3& half, int surface, int object) {
  const Vec3 ez = ex.cross(ey);
  const int base = static_cast<int>(m->vertices.size());
  for (int k = 0; k < 8; ++k) {
    const double sx = (k & 1) ? 1 : -1, sy = (k & 2) ? 1 : -1, sz = (k & 4) ? 1 : -1;
    m->vertices.push_back(c + sx * half.x() * ex + sy * half.y() * ey + sz * half.z() * ez);
  }
  static const int f[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : f) {
    m->AddTriangle(base + q[0], base + q[1], base + q[2], surface, object);
    m->AddTriangle(base + q[0], base + q[2], base + q[3], surface, object);
  }
}

// A convex blob (subdivided octahedron pushed to an ellipsoid with noise): tree crowns.
void AddBlob(Mesh* m, const Vec3& c, double radius_h, double radius_v, uint64_t seed, int surface, int object) {
  const int base = static_cast<int>(m->vertices.size());
  const int rings = 6, segs = 10;
  Rng rng(seed);
  m->vertices.push_back(c + Vec3(0, 0, radius_v));
  for (int r = 1; r < rings; ++r) {
    const double th = kPi * r / rings;
    for (int s = 0; s < segs; ++s) {
      const double ph = 2 * kPi * s / segs;
      const double jit = 1.0 + 0.18 * (rng.Uniform() - 0.5);
      m->vertices.push_back(c + Vec3(radius_h * jit * std::sin(th) * std::cos(ph),
                                     radius_h * jit * std::sin(th) * std::sin(ph), radius_v * jit * std::cos(th)));
    }
  }
  m->vertices.push_back(c - Vec3(0, 0, radius_v * 0.8));
  const int bottom = static_cast<int>(m->vertices.size()) - 1;
  auto ring = [&](int r, int s) { return base + 1 + (r - 1) * segs + ((s % segs) + segs) % segs; };
  for (int s = 0; s < segs; ++s) m->AddTriangle(base, ring(1, s), ring(1, s + 1), surface, object);
  for (int r = 1; r < rings - 1; ++r)
    for (int s = 0; s < segs; ++s) {
      const int a = ring(r, s), b = ring(r, s + 1), cc = ring(r + 1, s + 1), d = ring(r + 1, s);
      m->AddTriangle(a, d, cc, surface, object);
      m->AddTriangle(a, cc, b, surface, object);
    }
  for (int s = 0; s < segs; ++s) m->AddTriangle(bottom, ring(rings - 1, s + 1), ring(rings - 1, s), surface, object);
}

Vec3 Palette(Rng& rng, int kind) {
  // Facade colours of a Zurich quarter: creams, ochres, greys, pale tints.
  static const double plaster[][3] = {{0.86, 0.80, 0.68}, {0.80, 0.70, 0.52}, {0.88, 0.86, 0.80}, {0.74, 0.74, 0.72},
                                      {0.84, 0.72, 0.66}, {0.70, 0.76, 0.70}, {0.90, 0.84, 0.62}, {0.78, 0.66, 0.58},
                                      {0.66, 0.70, 0.76}, {0.92, 0.90, 0.86}, {0.72, 0.60, 0.48}, {0.82, 0.78, 0.74}};
  static const double stone[][3] = {{0.70, 0.66, 0.58}, {0.62, 0.60, 0.56}, {0.76, 0.70, 0.60}, {0.56, 0.58, 0.56}};
  static const double brick[][3] = {{0.58, 0.28, 0.20}, {0.64, 0.36, 0.24}, {0.50, 0.26, 0.22}, {0.70, 0.46, 0.32}};
  if (kind == 0) {
    const auto& c = plaster[rng.Int(0, 11)];
    return Vec3(c[0], c[1], c[2]);
  }
  if (kind == 1) {
    const auto& c = stone[rng.Int(0, 3)];
    return Vec3(c[0], c[1], c[2]);
  }
  const auto& c = brick[rng.Int(0, 3)];
  return Vec3(c[0], c[1], c[2]);
}

}  // namespace

City::City(const CityOptions& options, uint64_t seed) : options_(options) {
  cos_b_ = std::cos(DegToRad(options.grid_bearing_deg));
  sin_b_ = std::sin(DegToRad(options.grid_bearing_deg));
  LayoutStreets(Hash(seed, 1));
  MakeTerrain();
  MakeBuildings(Hash(seed, 2));
  // Own stream: a city without changes is the same with or without them drawn.
  MakeChanges(Hash(seed, 4));
  for (const Building& b : buildings_) MakeBuildingGeometry(b);
  MakeDetails(Hash(seed, 3));
  for (int c = 0; c < 2; ++c) {
    world_[c] = cadastral_;
    world_[c].Append(ground_mesh_);
    world_[c].Append(details_common_);
    world_[c].Append(details_[c]);
  }
}

Vec2 City::WorldFromLocal(const Vec2& ab) const {
  return options_.centre_world + WorldDirFromLocal(ab);
}
Vec2 City::WorldDirFromLocal(const Vec2& d) const {
  // a axis at bearing beta: (sin, cos); b axis 90 deg to its left: (-cos, sin).
  return Vec2(d.x() * sin_b_ - d.y() * cos_b_, d.x() * cos_b_ + d.y() * sin_b_);
}
Vec2 City::LocalFromWorld(const Vec2& en) const {
  const Vec2 d = en - options_.centre_world;
  return Vec2(d.x() * sin_b_ + d.y() * cos_b_, -d.x() * cos_b_ + d.y() * sin_b_);
}
double City::GroundHeight(const Vec2& en) const {
  const Vec2 ab = LocalFromWorld(en);
  return terrain_.HeightLocal(ab.x(), ab.y());
}
double City::ColumnStreetA(int i) const { return streets_[i].centre_m; }
double City::RowStreetB(int j) const { return streets_[options_.blocks_a + 1 + j].centre_m; }

void City::LayoutStreets(uint64_t seed) {
  Rng rng(seed);
  const int na = options_.blocks_a, nb = options_.blocks_b;
  auto make_axis = [&](int blocks, double len_lo, double len_hi, bool along_a, std::vector<double>* edges) {
    std::vector<Street> s(blocks + 1);
    std::vector<double> lens(blocks);
    for (auto& st : s) {
      st.along_a = along_a;
      st.width_m = rng.Uniform(10.0, 20.0);
      st.sidewalk_m = st.width_m >= 14 ? 3.0 : 2.4;
      st.parking = st.width_m >= 13;
      st.trees = st.width_m >= 16;
    }
    for (auto& l : lens) l = rng.Uniform(len_lo, len_hi);
    double x = 0;
    s[0].centre_m = 0;
    for (int k = 0; k < blocks; ++k) {
      x += s[k].width_m / 2 + lens[k] + s[k + 1].width_m / 2;
      s[k + 1].centre_m = x;
    }
    const double shift = x / 2;
    for (auto& st : s) st.centre_m -= shift;
    edges->clear();
    for (int k = 0; k <= blocks; ++k) {
      edges->push_back(s[k].centre_m - s[k].width_m / 2);
      edges->push_back(s[k].centre_m + s[k].width_m / 2);
    }
    return s;
  };
  std::vector<Street> cols = make_axis(na, 58, 84, false, &block_a_);
  std::vector<Street> rows = make_axis(nb, 50, 72, true, &block_b_);
  a_lo_ = block_a_.front();
  a_hi_ = block_a_.back();
  b_lo_ = block_b_.front();
  b_hi_ = block_b_.back();
  for (auto& c : cols) {
    c.lo_m = b_lo_;
    c.hi_m = b_hi_;
  }
  for (auto& r : rows) {
    r.lo_m = a_lo_;
    r.hi_m = a_hi_;
  }
  streets_ = cols;
  streets_.insert(streets_.end(), rows.begin(), rows.end());
}

void City::MakeTerrain() {
  const double margin = 36, spacing = 4;
  const double a0 = a_lo_ - margin, b0 = b_lo_ - margin;
  const int na = static_cast<int>(std::ceil((a_hi_ + margin - a0) / spacing)) + 1;
  const int nb = static_cast<int>(std::ceil((b_hi_ + margin - b0) / spacing)) + 1;
  std::vector<double> h(static_cast<size_t>(na) * nb);
  for (int j = 0; j < nb; ++j)
    for (int i = 0; i < na; ++i) {
      const double a = a0 + i * spacing, b = b0 + j * spacing;
      h[static_cast<size_t>(j) * na + i] = options_.ground_centre_m + options_.slope_a * a + options_.slope_b * b +
                                           0.9 * std::sin(a / 61.0 + 0.4) * std::cos(b / 47.0 - 0.3);
    }
  terrain_ = Terrain(a0, b0, spacing, na, nb, h);
  const int ground_surface = AddSurface(Surface{SurfaceKind::kGround});
  auto node = [&](int i, int j) {
    const Vec2 en = WorldFromLocal(Vec2(a0 + i * spacing, b0 + j * spacing));
    return Vec3(en.x(), en.y(), terrain_.NodeHeight(i, j));
  };
  for (int j = 0; j < nb; ++j)
    for (int i = 0; i < na; ++i) terrain_mesh_.AddVertex(node(i, j));
  auto id = [&](int i, int j) { return j * na + i; };
  for (int j = 0; j + 1 < nb; ++j)
    for (int i = 0; i + 1 < na; ++i) {
      // Counter-clockwise from above; split along (i,j)-(i+1,j+1) as HeightLocal.
      terrain_mesh_.AddTriangle(id(i, j), id(i + 1, j), id(i + 1, j + 1), ground_surface, 0);
      terrain_mesh_.AddTriangle(id(i, j), id(i + 1, j + 1), id(i, j + 1), ground_surface, 0);
    }
  // The rendered ground adds a skirt out to the horizon (flat at the border
  // heights) so that rays between buildings meet ground, not a void.
  ground_mesh_ = terrain_mesh_;
  std::vector<int> loop;
  for (int i = 0; i < na - 1; ++i) loop.push_back(id(i, 0));
  for (int j = 0; j < nb - 1; ++j) loop.push_back(id(na - 1, j));
  for (int i = na - 1; i > 0; --i) loop.push_back(id(i, nb - 1));
  for (int j = nb - 1; j > 0; --j) loop.push_back(id(0, j));
  const Vec2 centre = WorldFromLocal(Vec2(0, 0));
  std::vector<int> outer;
  for (int v : loop) {
    const Vec3 p = ground_mesh_.vertices[v];
    const Vec2 d = Vec2(p.x(), p.y()) - centre;
    const Vec2 q = centre + d * 25.0;
    outer.push_back(ground_mesh_.AddVertex(Vec3(q.x(), q.y(), p.z() - 1.0)));
  }
  const int n = static_cast<int>(loop.size());
  for (int k = 0; k < n; ++k) {
    const int a = loop[k], b = loop[(k + 1) % n], c = outer[(k + 1) % n], d = outer[k];
    ground_mesh_.AddTriangle(a, d, c, ground_surface, 0);
    ground_mesh_.AddTriangle(a, c, b, ground_surface, 0);
  }
}

double City::StreetWidthAtLocal(const Vec2& ab) const {
  double w = 0;
  for (const Street& s : streets_) {
    const double across = (s.along_a ? ab.y() : ab.x()) - s.centre_m;
    const double along = s.along_a ? ab.x() : ab.y();
    if (std::abs(across) <= s.width_m / 2 && along >= s.lo_m && along <= s.hi_m) w = std::max(w, s.width_m);
  }
  return w;
}

GroundInfo City::Ground(const Vec2& en) const {
  const Vec2 ab = LocalFromWorld(en);
  GroundInfo g;
  const Street* in[2] = {nullptr, nullptr};
  for (const Street& s : streets_) {
    const double across = (s.along_a ? ab.y() : ab.x()) - s.centre_m;
    const double along = s.along_a ? ab.x() : ab.y();
    if (std::abs(across) <= s.width_m / 2 && along >= s.lo_m - 1e-9 && along <= s.hi_m + 1e-9)
      in[s.along_a ? 0 : 1] = &s;
  }
  if (!in[0] && !in[1]) return g;  // courtyard or outside
  const Street& s = in[0] ? *in[0] : *in[1];
  g.width_m = s.width_m;
  g.across_m = (s.along_a ? ab.y() : ab.x()) - s.centre_m;
  g.along_m = s.along_a ? ab.x() : ab.y();
  if (in[0] && in[1]) {
    g.intersection = true;
    g.kind = GroundInfo::kRoad;
    // Sidewalk corners stay sidewalk.
    const Street& o = *in[1];
    const double across_o = ab.x() - o.centre_m;
    if (std::abs(g.across_m) > s.width_m / 2 - s.sidewalk_m && std::abs(across_o) > o.width_m / 2 - o.sidewalk_m)
      g.kind = GroundInfo::kSidewalk;
    return g;
  }
  // Distance along the street to the nearest crossing street edge.
  for (const Street& o : streets_) {
    if (o.along_a == s.along_a) continue;
    const double d = std::abs(g.along_m - o.centre_m) - o.width_m / 2;
    g.to_crossing_m = std::min(g.to_crossing_m, d);
  }
  const double edge = s.width_m / 2 - s.sidewalk_m;
  if (std::abs(g.across_m) > edge + 0.18)
    g.kind = GroundInfo::kSidewalk;
  else if (std::abs(g.across_m) > edge)
    g.kind = GroundInfo::kCurb;
  else
    g.kind = GroundInfo::kRoad;
  return g;
}

int City::AddSurface(const Surface& s) {
  surfaces_.push_back(s);
  return static_cast<int>(surfaces_.size()) - 1;
}

void City::MakeBuildings(uint64_t seed) {
  Rng rng(seed);
  const int na = options_.blocks_a, nb = options_.blocks_b;
  // A row of buildings along one side of a block. f0, f1: ends of the facade
  // line (local), in counter-clockwise order around the block, so the street
  // is on the right of f0 -> f1. corner_depth: depth of the first/last
  // building (0: use free depths), end_windows: the row ends are on streets.
  auto row = [&](Vec2 f0, Vec2 f1, double corner_depth, bool end_windows, bool shops) {
    const double len = (f1 - f0).norm();
    if (len < 6) return;
    const Vec2 t = (f1 - f0) / len;
    const Vec2 inward(-t.y(), t.x());
    std::vector<double> cuts{0};
    while (len - cuts.back() > 30) cuts.push_back(cuts.back() + rng.Uniform(8.0, 22.0));
    if (len - cuts.back() > 16)
      cuts.push_back(cuts.back() + (len - cuts.back()) / 2);
    cuts.push_back(len);
    const int n = static_cast<int>(cuts.size()) - 1;
    for (int k = 0; k < n; ++k) {
      const double w = cuts[k + 1] - cuts[k];
      if (w < 5) continue;
      // An occasional gap: a passage into the courtyard.
      if (k > 0 && k < n - 1 && rng.Chance(0.06)) continue;
      Building b;
      b.id = static_cast<int>(buildings_.size());
      b.seed = static_cast<uint32_t>(rng.Next());
      const bool at_end = (k == 0 || k == n - 1);
      const double depth = (corner_depth > 0 && at_end) ? corner_depth : rng.Uniform(10.0, 16.0);
      const Vec2 p0 = f0 + t * cuts[k], p1 = f0 + t * cuts[k + 1];
      const Vec2 p2 = p1 + inward * depth, p3 = p0 + inward * depth;
      const Vec2 l[4] = {p0, p1, p2, p3};
      double zmin = 1e9, zmax = -1e9;
      for (int c = 0; c < 4; ++c) {
        b.footprint[c] = WorldFromLocal(l[c]);
        const double z = terrain_.HeightLocal(l[c].x(), l[c].y());
        zmin = std::min(zmin, z);
        zmax = std::max(zmax, z);
      }
      b.z_ground = zmin;
      const double height = rng.Uniform(10.0, 25.0);
      b.z_eave = zmax + height;
      const double r = rng.Uniform();
      b.roof = r < 0.3 ? RoofType::kFlat : (r < 0.75 ? RoofType::kGabled : RoofType::kHipped);
      b.z_ridge = b.roof == RoofType::kFlat ? b.z_eave : b.z_eave + rng.Uniform(0.35, 0.6) * depth / 2 * 1.4;
      b.wall_windows = {true, k == n - 1 && end_windows, true, k == 0 && end_windows};
      const double m = rng.Uniform();
      b.material = m < 0.62 ? FacadeMaterial::kPlaster : (m < 0.82 ? FacadeMaterial::kStone : FacadeMaterial::kBrick);
      b.wall_rgb = Palette(rng, static_cast<int>(b.material));
      b.trim_rgb = b.material == FacadeMaterial::kPlaster ? Vec3(b.wall_rgb * 1.08 + Vec3::Constant(0.04))
                                                          : Vec3(0.80, 0.78, 0.72);
      b.trim_rgb = b.trim_rgb.cwiseMin(Vec3::Constant(0.95));
      const double fr = rng.Uniform();
      b.frame_rgb = fr < 0.5 ? Vec3(0.92, 0.92, 0.90) : (fr < 0.75 ? Vec3(0.25, 0.18, 0.12) : Vec3(0.30, 0.32, 0.33));
      b.shutters = b.material == FacadeMaterial::kPlaster && rng.Chance(0.35);
      const double sh = rng.Uniform();
      b.shutter_rgb = sh < 0.4 ? Vec3(0.22, 0.38, 0.24) : (sh < 0.7 ? Vec3(0.45, 0.30, 0.18) : Vec3(0.55, 0.56, 0.55));
      b.stone_base = b.material == FacadeMaterial::kPlaster && rng.Chance(0.4);
      b.shop = shops && rng.Chance(0.6);
      b.ground_floor_m = b.shop ? rng.Uniform(4.0, 4.8) : rng.Uniform(3.4, 4.2);
      b.floor_m = rng.Uniform(2.9, 3.5);
      b.window_w_m = rng.Uniform(1.0, 1.5);
      b.window_h_m = rng.Uniform(1.35, 1.85);
      b.window_spacing_m = std::max(b.window_w_m + 1.0, rng.Uniform(2.4, 3.6));
      b.recess_m = rng.Uniform(0.10, 0.20);
      const double rc = rng.Uniform();
      b.roof_rgb = b.roof == RoofType::kFlat ? Vec3(0.42, 0.42, 0.40)
                   : rc < 0.6                ? Vec3(0.56, 0.26, 0.16)
                   : rc < 0.85               ? Vec3(0.42, 0.22, 0.16)
                                             : Vec3(0.30, 0.30, 0.32);
      buildings_.push_back(b);
    }
  };
  // Core blocks: perimeter rows. South and north rows span the whole side
  // with corner buildings of depth D; west and east rows fill in between.
  for (int j = 0; j < nb; ++j)
    for (int i = 0; i < na; ++i) {
      const double a0 = block_a_[2 * i + 1], a1 = block_a_[2 * i + 2];
      const double b0 = block_b_[2 * j + 1], b1 = block_b_[2 * j + 2];
      const double D = rng.Uniform(13.0, 16.0);
      const bool shops_s = rng.Chance(0.5), shops_n = rng.Chance(0.5);
      row(Vec2(a0, b0), Vec2(a1, b0), D, true, shops_s);        // south side, street below
      row(Vec2(a1, b1), Vec2(a0, b1), D, true, shops_n);        // north side
      row(Vec2(a1, b0 + D), Vec2(a1, b1 - D), 0, false, false);  // east side
      row(Vec2(a0, b1 - D), Vec2(a0, b0 + D), 0, false, false);  // west side
    }
  // The ring outside the outer streets: one row facing the city, so that the
  // outer streets have facades on both sides too.
  for (int i = 0; i < na; ++i) {
    const double a0 = block_a_[2 * i + 1], a1 = block_a_[2 * i + 2];
    row(Vec2(a1, b_lo_), Vec2(a0, b_lo_), 0, false, false);  // below the south street, facing north
    row(Vec2(a0, b_hi_), Vec2(a1, b_hi_), 0, false, false);
  }
  for (int j = 0; j < nb; ++j) {
    const double b0 = block_b_[2 * j + 1], b1 = block_b_[2 * j + 2];
    row(Vec2(a_lo_, b0), Vec2(a_lo_, b1), 0, false, false);
    row(Vec2(a_hi_, b1), Vec2(a_hi_, b0), 0, false, false);
  }
}

const char* ToString(FacadeChange c) {
  switch (c) {
    case FacadeChange::kNone: return "none";
    case FacadeChange::kRepainted: return "repainted";
    case FacadeChange::kRenovated: return "renovated";
    case FacadeChange::kShopFront: return "shop_front";
  }
  return "none";
}

bool City::IsChanged(int surface) const {
  const Surface& s = surfaces_[surface];
  if (s.kind == SurfaceKind::kScaffold || s.kind == SurfaceKind::kScaffoldNet) return true;
  return s.kind == SurfaceKind::kWall && buildings_[s.building].change != FacadeChange::kNone;
}

// Exactly round(changes * buildings) buildings change, drawn without
// replacement, so that "a quarter of the facades" is a quarter.
void City::MakeChanges(uint64_t seed) {
  flight_look_ = buildings_;
  const int n = static_cast<int>(buildings_.size());
  const int changed = static_cast<int>(std::lround(std::clamp(options_.changes, 0.0, 1.0) * n));
  if (changed == 0) return;
  Rng rng(seed);
  std::vector<int> order(n);
  for (int i = 0; i < n; ++i) order[i] = i;
  for (int i = 0; i < changed; ++i) std::swap(order[i], order[rng.Int(i, n - 1)]);
  for (int k = 0; k < changed; ++k) {
    Building& b = buildings_[order[k]];
    const double r = rng.Uniform();
    b.change = r < 0.4 ? FacadeChange::kRepainted : r < 0.75 ? FacadeChange::kRenovated : FacadeChange::kShopFront;
    b.scaffolding = rng.Chance(0.3);
    flight_look_[b.id].change = b.change;
    flight_look_[b.id].scaffolding = b.scaffolding;
    ChangeLook(b.change, rng, &flight_look_[b.id]);
  }
}

// The new look keeps the geometry the details were built on (window
// columns, floors: balconies hang on them) and changes what a renovation
// changes.
void City::ChangeLook(FacadeChange change, Rng& rng, Building* look) const {
  const Building before = *look;
  auto new_colour = [&](int material) {
    Vec3 c = Palette(rng, material);
    for (int tries = 0; tries < 8 && (c - before.wall_rgb).norm() < 0.08; ++tries) c = Palette(rng, material);
    return c;
  };
  auto plaster_trim = [](const Vec3& wall) {
    return Vec3((wall * 1.08 + Vec3::Constant(0.04)).cwiseMin(Vec3::Constant(0.95)));
  };
  static const Vec3 frames[] = {Vec3(0.92, 0.92, 0.90), Vec3(0.25, 0.18, 0.12), Vec3(0.30, 0.32, 0.33),
                                Vec3(0.12, 0.12, 0.13)};
  look->seed = static_cast<uint32_t>(rng.Next());  // new weathering, new shop front and signs
  switch (change) {
    case FacadeChange::kNone:
      break;
    case FacadeChange::kRepainted:
      look->wall_rgb = new_colour(static_cast<int>(look->material));
      if (look->material == FacadeMaterial::kPlaster) look->trim_rgb = plaster_trim(look->wall_rgb);
      look->frame_rgb = frames[rng.Int(0, 3)];
      look->shutter_rgb = Vec3(rng.Uniform(0.15, 0.6), rng.Uniform(0.15, 0.5), rng.Uniform(0.12, 0.45));
      break;
    case FacadeChange::kRenovated: {
      const int m = (static_cast<int>(look->material) + rng.Int(1, 2)) % 3;
      look->material = static_cast<FacadeMaterial>(m);
      look->wall_rgb = new_colour(m);
      look->trim_rgb = look->material == FacadeMaterial::kPlaster ? plaster_trim(look->wall_rgb) : Vec3(0.80, 0.78, 0.72);
      look->frame_rgb = frames[rng.Int(0, 3)];
      look->shutters = look->material == FacadeMaterial::kPlaster && !before.shutters;
      look->stone_base = look->material == FacadeMaterial::kPlaster && !before.stone_base;
      look->window_h_m = std::clamp(before.window_h_m + (rng.Chance(0.5) ? 1 : -1) * rng.Uniform(0.25, 0.4), 1.2, 2.0);
      look->recess_m = rng.Uniform(0.04, 0.22);
      break;
    }
    case FacadeChange::kShopFront:
      look->shop = true;
      look->trim_rgb = Vec3(rng.Uniform(0.1, 0.9), rng.Uniform(0.1, 0.9), rng.Uniform(0.1, 0.9));
      break;
  }
}

// Tube scaffold in front of the street facade (wall 0): two rows of
// standards, ledgers and a deck every lift, and on some a debris net over
// the upper lifts. Only in the flight world.
void City::MakeScaffolding(const Building& b, double clearance_m, uint64_t seed, int* object) {
  Rng rng(seed);
  const Vec3 up = Vec3::UnitZ();
  const Vec3 p0(b.footprint[0].x(), b.footprint[0].y(), 0), p1(b.footprint[1].x(), b.footprint[1].y(), 0);
  const Vec3 t = (p1 - p0).normalized(), out = t.cross(up);
  const double len = (p1 - p0).norm();
  const double z0 = b.z_ground - 0.5, top = b.z_eave + 1.0, lift = 2.0, bay = 2.5;
  const double inner = clearance_m + 0.35, outer = inner + 0.75;  // the two rows of standards
  Surface tube;
  tube.kind = SurfaceKind::kScaffold;
  tube.building = b.id;
  tube.rgb = Vec3(0.62, 0.63, 0.64);
  tube.seed = static_cast<uint32_t>(rng.Next());
  const int s_tube = AddSurface(tube);
  Surface deck = tube;
  deck.rgb = Vec3(0.55, 0.44, 0.28);
  deck.seed = static_cast<uint32_t>(rng.Next());
  const int s_deck = AddSurface(deck);
  Mesh& m = details_[1];
  const int bays = std::max(1, static_cast<int>(std::ceil(len / bay)));
  const double h_total = top - z0;
  for (int i = 0; i <= bays; ++i)
    for (const double off : {inner, outer}) {
      const Vec3 c = p0 + t * (len * i / bays) + out * off + up * (z0 + h_total / 2);
      AddBox(&m, c, t, out, Vec3(0.025, 0.025, h_total / 2), s_tube, *object);
    }
  for (double z = z0 + lift; z < top; z += lift) {
    for (const double off : {inner, outer}) {
      const Vec3 c = p0 + t * (len / 2) + out * off + up * (z + 1.0);
      AddBox(&m, c, t, out, Vec3(len / 2, 0.025, 0.025), s_tube, *object);
    }
    AddBox(&m, p0 + t * (len / 2) + out * ((inner + outer) / 2) + up * z, t, out, Vec3(len / 2, 0.36, 0.025), s_deck,
           *object);
  }
  if (rng.Chance(0.5)) {
    Surface net = tube;
    net.kind = SurfaceKind::kScaffoldNet;
    net.rgb = rng.Chance(0.5) ? Vec3(0.86, 0.88, 0.86) : Vec3(0.22, 0.42, 0.30);
    net.seed = static_cast<uint32_t>(rng.Next());
    const double zn = z0 + lift * rng.Int(1, 3);
    AddBox(&m, p0 + t * (len / 2) + out * (outer + 0.06) + up * ((zn + top) / 2), t, out, Vec3(len / 2, 0.01, (top - zn) / 2),
           AddSurface(net), *object);
  }
  ++*object;
}

void City::MakeBuildingGeometry(const Building& b) {
  const Vec3 up = Vec3::UnitZ();
  const double z_base = b.z_ground - 1.5;  // walls start below the terrain: no gaps on slopes
  Vec3 P[4], T[4];
  for (int c = 0; c < 4; ++c) {
    P[c] = Vec3(b.footprint[c].x(), b.footprint[c].y(), z_base);
    T[c] = Vec3(b.footprint[c].x(), b.footprint[c].y(), b.z_eave);
  }
  // Ridge along edge 0 (parallel to the street): between the midpoints of edges 3 and 1.
  const Vec3 r0 = Vec3((P[3] + P[0]).x() / 2, (P[3] + P[0]).y() / 2, b.z_ridge);
  const Vec3 r1 = Vec3((P[1] + P[2]).x() / 2, (P[1] + P[2]).y() / 2, b.z_ridge);
  const Vec3 t_hat = (T[1] - T[0]).normalized();
  const double length = (T[1] - T[0]).norm();
  const double depth = (T[3] - T[0]).norm();
  double inset = b.roof == RoofType::kHipped ? std::min(depth / 2, length / 2 - 0.5) : 0;
  inset = std::max(inset, 0.0);
  const Vec3 h0 = r0 + inset * t_hat, h1 = r1 - inset * t_hat;

  for (int w = 0; w < 4; ++w) {
    const int a = w, c = (w + 1) % 4;
    Surface s;
    s.kind = SurfaceKind::kWall;
    s.building = b.id;
    s.wall = w;
    s.origin = Vec3(P[a].x(), P[a].y(), b.z_ground);
    s.u_axis = (P[c] - P[a]).normalized();
    s.v_axis = up;
    s.length_m = (P[c] - P[a]).norm();
    s.rgb = b.wall_rgb;
    s.seed = b.seed + 31u * static_cast<uint32_t>(w);
    const int sid = AddSurface(s);
    std::vector<Vec3> poly{P[a], P[c], T[c]};
    // Gable walls (edges 1 and 3) of a gabled roof reach the ridge.
    if (b.roof == RoofType::kGabled && (w == 1 || w == 3)) poly.push_back(w == 1 ? r1 : r0);
    poly.push_back(T[a]);
    cadastral_.AddPolygon(poly, sid, b.id);
  }
  Surface roof;
  roof.kind = SurfaceKind::kRoof;
  roof.building = b.id;
  roof.rgb = b.roof_rgb;
  roof.seed = b.seed + 7u;
  auto add_roof = [&](const std::vector<Vec3>& poly, const Vec3& along) {
    Surface s = roof;
    s.origin = poly[0];
    s.u_axis = along.normalized();
    const Vec3 n = (poly[1] - poly[0]).cross(poly[2] - poly[0]).normalized();
    s.v_axis = n.cross(s.u_axis).normalized();  // up the slope
    if (s.v_axis.z() < 0) s.v_axis = -s.v_axis;
    cadastral_.AddPolygon(poly, AddSurface(s), b.id);
  };
  switch (b.roof) {
    case RoofType::kFlat:
      add_roof({T[0], T[1], T[2], T[3]}, t_hat);
      break;
    case RoofType::kGabled:
      add_roof({T[0], T[1], r1, r0}, t_hat);
      add_roof({T[2], T[3], r0, r1}, -t_hat);
      break;
    case RoofType::kHipped:
      add_roof({T[0], T[1], h1, h0}, t_hat);
      add_roof({T[2], T[3], h0, h1}, -t_hat);
      add_roof({T[1], T[2], h1}, (T[2] - T[1]));
      add_roof({T[3], T[0], h0}, (T[0] - T[3]));
      break;
  }
}

void City::MakeDetails(uint64_t seed) {
  const Vec3 up = Vec3::UnitZ();
  int object = static_cast<int>(buildings_.size());
  auto surface = [&](SurfaceKind k, const Vec3& rgb, uint32_t s, int building = -1) {
    Surface sf;
    sf.kind = k;
    sf.rgb = rgb;
    sf.seed = s;
    sf.building = building;
    return AddSurface(sf);
  };
  // ---- on the buildings: balconies, shop signs, awnings ------------------------
  std::vector<double> balcony_depth(buildings_.size(), 0.0);  // a scaffold stands in front of them
  for (const Building& b : buildings_) {
    Rng rng(Hash(seed, 100, static_cast<uint64_t>(b.id)));
    const Vec3 p0(b.footprint[0].x(), b.footprint[0].y(), 0), p1(b.footprint[1].x(), b.footprint[1].y(), 0);
    const Vec3 t = (p1 - p0).normalized();
    const Vec3 out = t.cross(up);  // outward normal of the front wall
    const double len = (p1 - p0).norm();
    const int ncols = std::max(1, static_cast<int>((len - 1.0) / b.window_spacing_m));
    const double margin = (len - ncols * b.window_spacing_m) / 2;
    const int floors = std::max(1, static_cast<int>((b.z_eave - b.z_ground - b.ground_floor_m - 0.6) / b.floor_m));
    if (rng.Chance(0.3) && floors >= 2) {
      const double depth = rng.Uniform(1.0, 1.5);
      balcony_depth[b.id] = depth;
      const int every = rng.Chance(0.5) ? 1 : 2;
      const Vec3 slab_rgb = b.trim_rgb * 0.9;
      const int s_slab = surface(SurfaceKind::kBalcony, slab_rgb, b.seed + 1, b.id);
      const double rr = rng.Uniform();
      const Vec3 rail_rgb = rr < 0.35 ? Vec3(0.18, 0.18, 0.19) : rr < 0.7 ? Vec3(0.85, 0.85, 0.82) : Vec3(0.30, 0.36, 0.30);
      const int s_rail = surface(SurfaceKind::kRailing, rail_rgb, b.seed + 2, b.id);
      surfaces_[s_rail].origin = p0;
      surfaces_[s_rail].u_axis = t;  // bars run across the facade direction
      for (int f = 1; f <= floors; ++f)
        for (int c = (f % 2 == 0 && every == 2) ? 1 : 0; c < ncols; c += every) {
          const double s_mid = margin + (c + 0.5) * b.window_spacing_m;
          const double z = b.z_ground + b.ground_floor_m + (f - 1) * b.floor_m;
          const double half_w = (b.window_w_m + 1.0) / 2;
          const Vec3 base = p0 + t * s_mid + Vec3(0, 0, z);
          AddBox(&details_common_, base + out * (depth / 2) + Vec3(0, 0, -0.08), t, out,
                 Vec3(half_w, depth / 2, 0.08), s_slab, object);
          AddBox(&details_common_, base + out * (depth - 0.03) + Vec3(0, 0, 0.5), t, out, Vec3(half_w, 0.03, 0.5),
                 s_rail, object);
          for (int side = -1; side <= 1; side += 2)
            AddBox(&details_common_, base + t * (side * (half_w - 0.03)) + out * (depth / 2) + Vec3(0, 0, 0.5), t,
                   out, Vec3(0.03, depth / 2, 0.5), s_rail, object);
          ++object;
        }
    }
    if (b.shop) {
      const double zg = b.z_ground;
      // Protruding sign (blade sign) at one end, in both conditions; its face
      // pattern changes with the condition in the shader.
      if (rng.Chance(0.7)) {
        const double s_pos = rng.Uniform(0.8, std::max(1.0, len - 0.8));
        const int s_sign = surface(SurfaceKind::kSign, Vec3(0.8, 0.2, 0.2), static_cast<uint32_t>(rng.Next()), b.id);
        AddBox(&details_common_, p0 + t * s_pos + out * 0.55 + Vec3(0, 0, zg + b.ground_floor_m - 0.2), t, out,
               Vec3(0.05, 0.45, 0.4), s_sign, object++);
      }
      // Awnings over the shop windows: out in summer (A), often rolled in (B).
      if (rng.Chance(0.55)) {
        const double reach = rng.Uniform(1.2, 1.8), drop = rng.Uniform(0.5, 0.8);
        const double z_top = zg + b.ground_floor_m - 0.7;
        const double s0 = margin * 0.5, s1 = len - margin * 0.5;
        const Vec3 c0 = p0 + t * s0 + Vec3(0, 0, z_top), c1 = p0 + t * s1 + Vec3(0, 0, z_top);
        const Vec3 d0 = c0 + out * reach - Vec3(0, 0, drop), d1 = c1 + out * reach - Vec3(0, 0, drop);
        const double hue = rng.Uniform();
        const Vec3 rgb = hue < 0.3 ? Vec3(0.55, 0.12, 0.10) : hue < 0.6 ? Vec3(0.12, 0.30, 0.16) : Vec3(0.70, 0.62, 0.40);
        for (int cond = 0; cond < 2; ++cond) {
          if (cond == 1 && rng.Chance(0.6)) continue;
          const int s_aw = surface(SurfaceKind::kAwning, rgb, static_cast<uint32_t>(rng.Next()), b.id);
          surfaces_[s_aw].origin = p0;
          surfaces_[s_aw].u_axis = t;  // stripes along the facade
          Mesh& m = details_[cond];
          const int v0 = m.AddVertex(c0), v1 = m.AddVertex(c1), v2 = m.AddVertex(d1), v3 = m.AddVertex(d0);
          m.AddTriangle(v0, v3, v2, s_aw, object);
          m.AddTriangle(v0, v2, v1, s_aw, object);
          // Valance: the short vertical flap at the front.
          const int v4 = m.AddVertex(d0 - Vec3(0, 0, 0.25)), v5 = m.AddVertex(d1 - Vec3(0, 0, 0.25));
          m.AddTriangle(v3, v4, v5, s_aw, object);
          m.AddTriangle(v3, v5, v2, s_aw, object);
          ++object;
        }
      }
    }
  }
  // ---- along the streets: cars, trees, lamp posts, benches ---------------------
  Rng rng(Hash(seed, 200));
  for (size_t si = 0; si < streets_.size(); ++si) {
    const Street& st = streets_[si];
    // Local helpers: a point at (along, across) of this street, and its world position.
    auto local = [&](double along, double across) {
      return st.along_a ? Vec2(along, st.centre_m + across) : Vec2(st.centre_m + across, along);
    };
    auto world = [&](double along, double across, double dz) {
      const Vec2 ab = local(along, across);
      const Vec2 en = WorldFromLocal(ab);
      return Vec3(en.x(), en.y(), terrain_.HeightLocal(ab.x(), ab.y()) + dz);
    };
    const Vec2 along_dir2 = WorldDirFromLocal(st.along_a ? Vec2(1, 0) : Vec2(0, 1));
    const Vec3 ax(along_dir2.x(), along_dir2.y(), 0);
    const Vec3 ay = up.cross(ax);  // across (+ side)
    auto free_of_crossings = [&](double along, double clearance) {
      for (const Street& o : streets_)
        if (o.along_a != st.along_a && std::abs(along - o.centre_m) < o.width_m / 2 + clearance) return false;
      return along > st.lo_m + clearance && along < st.hi_m - clearance;
    };
    for (int side = -1; side <= 1; side += 2) {
      // Parked cars: a different set in each condition.
      if (st.parking)
        for (int cond = 0; cond < 2; ++cond) {
          Rng crng(Hash(seed, 300 + cond, si * 2 + (side > 0)));
          double along = st.lo_m + crng.Uniform(0, 6);
          while (along < st.hi_m) {
            const double len = crng.Uniform(3.9, 4.8);
            if (free_of_crossings(along + len / 2, 5.0) && crng.Chance(0.6)) {
              const double across = side * (st.width_m / 2 - st.sidewalk_m - 1.1);
              const Vec3 base = world(along + len / 2, across, 0);
              static const double car_rgb[][3] = {{0.75, 0.75, 0.76}, {0.08, 0.08, 0.09}, {0.55, 0.08, 0.07},
                                                  {0.12, 0.20, 0.42}, {0.92, 0.92, 0.90}, {0.35, 0.36, 0.38},
                                                  {0.20, 0.30, 0.22}, {0.62, 0.55, 0.42}};
              const auto& c = car_rgb[crng.Int(0, 7)];
              const int s_body = surface(SurfaceKind::kCarBody, Vec3(c[0], c[1], c[2]), static_cast<uint32_t>(crng.Next()));
              const int s_glass = surface(SurfaceKind::kCarGlass, Vec3(0.05, 0.06, 0.07), 0);
              const int s_wheel = surface(SurfaceKind::kWheel, Vec3(0.04, 0.04, 0.04), 0);
              const double w = crng.Uniform(1.7, 1.9), hb = crng.Uniform(0.65, 0.8);
              AddBox(&details_[cond], base + Vec3(0, 0, 0.32 + hb / 2), ax, ay, Vec3(len / 2, w / 2, hb / 2), s_body,
                     object);
              AddBox(&details_[cond], base + Vec3(0, 0, 0.32 + hb + 0.28) - ax * 0.2, ax, ay,
                     Vec3(len * 0.27, w / 2 - 0.08, 0.28), s_glass, object);
              for (int wx = -1; wx <= 1; wx += 2)
                for (int wy = -1; wy <= 1; wy += 2)
                  AddBox(&details_[cond], base + ax * (wx * len * 0.32) + ay * (wy * (w / 2 - 0.1)) + Vec3(0, 0, 0.32),
                         ax, ay, Vec3(0.32, 0.12, 0.32), s_wheel, object);
              ++object;
            }
            along += len + crng.Uniform(0.8, 3.0);
          }
        }
      // Trees on the sidewalk of wide streets: in leaf (A) or bare (B).
      if (st.trees) {
        double along = st.lo_m + rng.Uniform(4, 10);
        while (along < st.hi_m) {
          if (free_of_crossings(along, 4.0)) {
            const double across = side * (st.width_m / 2 - 2.1);
            const Vec3 base = world(along, across, 0);
            const double trunk_h = rng.Uniform(2.8, 3.6), crown_r = rng.Uniform(1.7, 2.3);
            const int s_trunk = surface(SurfaceKind::kTrunk, Vec3(0.28, 0.22, 0.17), 0);
            AddBox(&details_common_, base + Vec3(0, 0, trunk_h / 2 + 0.5), ax, ay, Vec3(0.14, 0.14, trunk_h / 2 + 0.5),
                   s_trunk, object);
            const Vec3 crown_c = base + Vec3(0, 0, trunk_h + crown_r * 0.9);
            const int s_crown = surface(SurfaceKind::kCrown, Vec3(0.20, 0.33, 0.12), static_cast<uint32_t>(rng.Next()));
            AddBlob(&details_[0], crown_c, crown_r, crown_r * 1.05, rng.Next(), s_crown, object);
            const int s_branch = surface(SurfaceKind::kBranch, Vec3(0.26, 0.21, 0.17), 0);
            for (int k = 0; k < 6; ++k) {
              const double ang = 2 * kPi * (k + rng.Uniform(0, 0.5)) / 6;
              const Vec3 dir = (Vec3(std::cos(ang), std::sin(ang), 0) * 0.6 + Vec3(0, 0, 1)).normalized();
              const double bl = crown_r * rng.Uniform(1.0, 1.5);
              const Vec3 ex = dir, ey = dir.cross(up).normalized();
              AddBox(&details_[1], base + Vec3(0, 0, trunk_h) + dir * (bl / 2), ex, ey, Vec3(bl / 2, 0.05, 0.05),
                     s_branch, object);
            }
            AddBox(&details_[1], base + Vec3(0, 0, trunk_h + crown_r * 0.6), ax, ay, Vec3(0.1, 0.1, crown_r * 0.6),
                   s_trunk, object);
            // A bench next to some trees.
            if (rng.Chance(0.3)) {
              const int s_bench = surface(SurfaceKind::kBench, Vec3(0.42, 0.30, 0.18), 0);
              AddBox(&details_common_, world(along + 1.8, across - side * 0.4, 0.45), ax, ay, Vec3(0.8, 0.22, 0.05),
                     s_bench, object);
              AddBox(&details_common_, world(along + 1.8, across - side * 0.4, 0.22), ax, ay, Vec3(0.7, 0.18, 0.22),
                     s_bench, object);
            }
            ++object;
          }
          along += rng.Uniform(9, 14);
        }
      }
      // Lamp posts at the curb, alternating sides.
      double along = st.lo_m + rng.Uniform(3, 15) + (side > 0 ? 12 : 0);
      while (along < st.hi_m) {
        if (free_of_crossings(along, 2.0)) {
          const double across = side * (st.width_m / 2 - st.sidewalk_m + 0.35);
          const Vec3 base = world(along, across, 0);
          const int s_pole = surface(SurfaceKind::kPole, Vec3(0.22, 0.24, 0.24), 0);
          AddBox(&details_common_, base + Vec3(0, 0, 2.9), ax, ay, Vec3(0.07, 0.07, 3.0), s_pole, object);
          AddBox(&details_common_, base + Vec3(0, 0, 5.8) - ay * (side * 0.6), ax, ay, Vec3(0.05, 0.6, 0.05), s_pole,
                 object);
          AddBox(&details_common_, base + Vec3(0, 0, 5.7) - ay * (side * 1.1), ax, ay, Vec3(0.25, 0.15, 0.08), s_pole,
                 object);
          ++object;
        }
        along += rng.Uniform(24, 32);
      }
    }
  }
  // Last, so that everything else (surfaces, objects) is the same as in the
  // city without changes.
  for (const Building& b : buildings_)
    if (b.scaffolding) MakeScaffolding(b, balcony_depth[b.id], Hash(seed, 150, static_cast<uint64_t>(b.id)), &object);
}

}  // namespace mavloc::synth
