// The synthetic city of mavloc-synth: a quarter of streets and perimeter
// blocks near ETH Zurich on a sloping terrain, with two geometries:
//  - the cadastral model (block walls and LOD2 roofs: gabled, hipped, flat),
//    what a city office publishes and what model/cadastral.obj holds, and
//  - the rendered world: the same walls and roofs plus what the model lacks
//    (balconies, shop signs, awnings, parked cars, trees, lamp posts,
//    benches) and the terrain, in two appearance conditions (A: panoramas,
//    B: flights; leafless trees, other cars, fewer awnings in B).
// With CityOptions::changes > 0 a share of the buildings also changed
// between A and B (repainted, renovated, a new shop front, scaffolding up),
// as a city does in the months or years between its street-level imagery
// and a flight; City::Look() gives a building's appearance in a condition.
// Window recesses are not triangles: the shader traces them analytically
// (parallax against the wall plane), so the cadastral wall stays exactly the
// rendered wall and model edges land on rendered edges.
//
// Frames: the world frame is LV03 (E, N, U); the city is laid out in a local
// grid frame (a, b) rotated by grid_bearing_deg and centred on centre_world.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "builder/mesh.h"
#include "common/rotation.h"
#include "tools/synth/rng.h"

namespace mavloc::synth {

enum class RoofType : uint8_t { kFlat, kGabled, kHipped };
enum class FacadeMaterial : uint8_t { kPlaster, kStone, kBrick };

struct CityOptions {
  int blocks_a = 3;                 // core blocks along the local a axis
  int blocks_b = 2;                 // core blocks along the local b axis
  double grid_bearing_deg = 67;     // bearing of the local a axis, clockwise from grid North
  Vec2 centre_world{683800.0, 247900.0};  // LV03 E, N of the city centre
  double ground_centre_m = 466;     // terrain height at the centre
  double slope_a = 0.012;           // terrain slope along a (rise per metre)
  double slope_b = 0.042;           // along b: the streets along b climb
  double changes = 0;               // share of the buildings changed between A and B, [0, 1]
};

// What happened to a building's facades between the panoramas (A) and the
// flights (B). None of it is in the cadastral model.
enum class FacadeChange : uint8_t {
  kNone,
  kRepainted,  // new colours of walls, trim, frames and shutters; new weathering
  kRenovated,  // new cladding material, new windows (frames, height, recess), shutters and base changed
  kShopFront,  // the ground floor: a shop front replaced (new signs and glazing) or a new one
};
const char* ToString(FacadeChange c);

// A TIN on a regular grid in the local frame; Height() interpolates on the
// very triangles that terrain.obj holds, so objects stand exactly on it.
class Terrain {
 public:
  Terrain() = default;
  Terrain(double a0, double b0, double spacing_m, int nodes_a, int nodes_b, std::vector<double> heights);
  double HeightLocal(double a, double b) const;
  int nodes_a() const { return na_; }
  int nodes_b() const { return nb_; }
  double a0() const { return a0_; }
  double b0() const { return b0_; }
  double spacing() const { return spacing_; }
  double NodeHeight(int i, int j) const { return h_[static_cast<size_t>(j) * na_ + i]; }

 private:
  double a0_ = 0, b0_ = 0, spacing_ = 1;
  int na_ = 0, nb_ = 0;
  std::vector<double> h_;
};

struct Street {
  bool along_a = true;  // runs along the local a axis (else along b)
  double centre_m = 0;  // b of the centre line (along_a) or a (along b)
  double width_m = 12;  // facade to facade
  double sidewalk_m = 2.5;
  double lo_m = 0, hi_m = 0;  // extent along its axis
  bool parking = false;
  bool trees = false;
};

struct Building {
  int id = 0;
  std::array<Vec2, 4> footprint;  // world E, N; counter-clockwise; edge 0 (0->1) faces the street
  double z_ground = 0;            // lowest terrain under the footprint
  double z_eave = 0, z_ridge = 0;
  RoofType roof = RoofType::kFlat;
  std::array<bool, 4> wall_windows{true, false, true, false};
  // Facade appearance.
  FacadeMaterial material = FacadeMaterial::kPlaster;
  Vec3 wall_rgb{0.8, 0.75, 0.65}, trim_rgb{0.9, 0.9, 0.88}, frame_rgb{0.95, 0.95, 0.95},
      shutter_rgb{0.2, 0.35, 0.2}, roof_rgb{0.55, 0.25, 0.15};
  bool shutters = false;
  bool stone_base = false;
  bool shop = false;
  double ground_floor_m = 4.0, floor_m = 3.2;
  double window_w_m = 1.2, window_h_m = 1.6, window_spacing_m = 3.0, recess_m = 0.15;
  uint32_t seed = 0;
  // Between the panoramas and the flights (CityOptions::changes).
  FacadeChange change = FacadeChange::kNone;
  bool scaffolding = false;  // scaffold (and on some a net) in front of the street facade in B
};

enum class SurfaceKind : uint8_t {
  kWall, kRoof, kGround, kBalcony, kRailing, kAwning, kSign, kCarBody, kCarGlass, kWheel,
  kTrunk, kCrown, kBranch, kPole, kBench, kScaffold, kScaffoldNet
};

// What a triangle is, for the shader: per-triangle mesh.material indexes
// City::surfaces().
struct Surface {
  SurfaceKind kind = SurfaceKind::kWall;
  int building = -1;  // owning building, -1 if none
  int wall = -1;      // wall edge index 0..3 for kWall
  Vec3 origin = Vec3::Zero();  // wall/roof coordinates: s = (p - origin).u, t = (p - origin).v
  Vec3 u_axis = Vec3::UnitX();
  Vec3 v_axis = Vec3::UnitZ();
  double length_m = 0;  // wall length
  Vec3 rgb{0.5, 0.5, 0.5};
  uint32_t seed = 0;
};

// Where a ground point lies, for the asphalt / sidewalk / marking shader.
struct GroundInfo {
  enum Kind : uint8_t { kRoad, kSidewalk, kCurb, kCourtyard } kind = kCourtyard;
  bool intersection = false;
  double along_m = 0;    // along the street
  double across_m = 0;   // signed from the centre line
  double to_crossing_m = 1e9;  // distance along the street to the nearest intersection edge
  double width_m = 0;
};

class City {
 public:
  City(const CityOptions& options, uint64_t seed);

  const CityOptions& options() const { return options_; }
  const Terrain& terrain() const { return terrain_; }
  const std::vector<Street>& streets() const { return streets_; }
  const std::vector<Building>& buildings() const { return buildings_; }
  const std::vector<Surface>& surfaces() const { return surfaces_; }
  // A building's appearance in a condition (0 = A, 1 = B): the same
  // geometry, in B the changed look of a changed building.
  const Building& Look(int building, int condition) const {
    return condition == 0 ? buildings_[building] : flight_look_[building];
  }
  // Whether a surface looks different in B than in A because the city
  // changed (a changed building's walls, scaffolding); trees, cars, signs and
  // awnings differ between the conditions in every city and are not counted.
  bool IsChanged(int surface) const;

  // The cadastral model (walls + roofs); material = surface index, object = building id.
  const Mesh& cadastral() const { return cadastral_; }
  // The terrain TIN alone (terrain.obj) and the rendered ground (TIN + a far skirt to the horizon).
  const Mesh& terrain_mesh() const { return terrain_mesh_; }
  // The whole rendered world of one condition (0 = A, 1 = B).
  const Mesh& world(int condition) const { return world_[condition]; }

  // Frames.
  Vec2 WorldFromLocal(const Vec2& ab) const;
  Vec2 LocalFromWorld(const Vec2& en) const;
  Vec2 WorldDirFromLocal(const Vec2& ab_dir) const;
  double GroundHeight(const Vec2& en) const;  // terrain U at world E, N
  GroundInfo Ground(const Vec2& en) const;
  // Street grid: centre of column street i (along b) and row street j (along a), local.
  double ColumnStreetA(int i) const;
  double RowStreetB(int j) const;
  int NumColumnStreets() const { return options_.blocks_a + 1; }
  int NumRowStreets() const { return options_.blocks_b + 1; }
  const Street& ColumnStreet(int i) const { return streets_[i]; }
  const Street& RowStreet(int j) const { return streets_[options_.blocks_a + 1 + j]; }
  // Local (a, b) of the intersection of column street i and row street j.
  Vec2 NodeLocal(int i, int j) const { return Vec2(ColumnStreetA(i), RowStreetB(j)); }
  // Width of the street under a local point (0 if none; the wider at intersections).
  double StreetWidthAtLocal(const Vec2& ab) const;

 private:
  void LayoutStreets(uint64_t seed);
  void MakeTerrain();
  void MakeBuildings(uint64_t seed);
  void MakeChanges(uint64_t seed);
  void ChangeLook(FacadeChange change, Rng& rng, Building* look) const;
  void MakeScaffolding(const Building& b, double clearance_m, uint64_t seed, int* object);
  void MakeBuildingGeometry(const Building& b);
  void MakeDetails(uint64_t seed);
  int AddSurface(const Surface& s);

  CityOptions options_;
  double cos_b_ = 1, sin_b_ = 0;  // rotation of the local frame
  std::vector<double> block_a_, block_b_;  // block edge coordinates (street centre lines are between)
  Terrain terrain_;
  std::vector<Street> streets_;
  std::vector<Building> buildings_;
  std::vector<Building> flight_look_;  // buildings_ as they look in B
  std::vector<Surface> surfaces_;
  Mesh cadastral_, terrain_mesh_, ground_mesh_;
  Mesh details_common_, details_[2];
  Mesh world_[2];
  double a_lo_ = 0, a_hi_ = 0, b_lo_ = 0, b_hi_ = 0;  // street grid extent (local)
};

}  // namespace mavloc::synth
