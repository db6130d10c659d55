// A triangle mesh in world coordinates (doubles: E ~ 683000 m does not fit a
// float, docs/design.md#world-coordinates) with a material id and an object
// id per triangle, and the Wavefront OBJ reader/writer used for
// model/cadastral.obj and model/terrain.obj (docs/dataset.md#dataset-layout).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "common/rotation.h"

namespace mavloc {

struct Mesh {
  std::vector<Vec3> vertices;                // world coordinates, metres
  std::vector<std::array<int, 3>> triangles;  // indices into vertices, counter-clockwise seen from outside
  std::vector<int> material;                  // per triangle; meaning is the caller's (0 when read from OBJ)
  std::vector<int> object;                    // per triangle; OBJ: index of the `o`/`g` group, from 0

  size_t NumTriangles() const { return triangles.size(); }
  int AddVertex(const Vec3& p);
  void AddTriangle(int a, int b, int c, int material_id, int object_id);
  // A planar polygon (vertex positions in order), triangulated by ear clipping.
  // Throws std::invalid_argument if it has fewer than 3 vertices or is degenerate.
  void AddPolygon(const std::vector<Vec3>& polygon, int material_id, int object_id);
  // Appends all triangles of other (ids kept).
  void Append(const Mesh& other);

  Vec3 TriangleNormal(size_t t) const;  // unit geometric normal (right-hand rule)
  // Axis-aligned bounds; zero vectors for an empty mesh.
  void Bounds(Vec3* lo, Vec3* hi) const;
};

// Triangulates a simple planar polygon (convex or concave, no holes) by ear
// clipping in its best-fit plane. Returns triangles as index triples into the
// polygon, oriented like the polygon. Returns an empty vector if the polygon
// is degenerate (fewer than 3 distinct vertices or zero area).
std::vector<std::array<int, 3>> TriangulatePolygon(const std::vector<Vec3>& polygon);

// Reads `v` and `f` records (f with v, v/vt, v//vn, v/vt/vn forms, negative
// relative indices, polygons of any size); `o` and `g` start a new object id;
// other records (vt, vn, usemtl, mtllib, s, l) are ignored. Throws InputError
// with the line for malformed numbers, bad indices or degenerate faces.
Mesh ReadObj(const std::string& path);
Mesh ParseObj(const std::string& text, const std::string& name_for_errors);

// Writes vertices with `decimals` decimals (>= 3, docs/dataset.md#dataset-layout), one `o` group
// per object id (in first-appearance order) and triangle faces. Atomic.
void WriteObj(const std::string& path, const Mesh& mesh, int decimals = 3, const std::string& header_comment = "");

}  // namespace mavloc
