#include "builder/mesh.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

#include "common/dataset_io.h"
#include "common/error.h"

namespace mavloc {

int Mesh::AddVertex(const Vec3& p) {
  vertices.push_back(p);
  return static_cast<int>(vertices.size()) - 1;
}

void Mesh::AddTriangle(int a, int b, int c, int material_id, int object_id) {
  triangles.push_back({a, b, c});
  material.push_back(material_id);
  object.push_back(object_id);
}

void Mesh::AddPolygon(const std::vector<Vec3>& polygon, int material_id, int object_id) {
  const auto tris = TriangulatePolygon(polygon);
  if (tris.empty()) throw std::invalid_argument("AddPolygon: degenerate polygon");
  const int base = static_cast<int>(vertices.size());
  for (const Vec3& p : polygon) vertices.push_back(p);
  for (const auto& t : tris) AddTriangle(base + t[0], base + t[1], base + t[2], material_id, object_id);
}

void Mesh::Append(const Mesh& other) {
  const int base = static_cast<int>(vertices.size());
  vertices.insert(vertices.end(), other.vertices.begin(), other.vertices.end());
  for (size_t t = 0; t < other.triangles.size(); ++t) {
    const auto& tri = other.triangles[t];
    AddTriangle(base + tri[0], base + tri[1], base + tri[2], other.material[t], other.object[t]);
  }
}

Vec3 Mesh::TriangleNormal(size_t t) const {
  const auto& tri = triangles[t];
  const Vec3 n = (vertices[tri[1]] - vertices[tri[0]]).cross(vertices[tri[2]] - vertices[tri[0]]);
  const double len = n.norm();
  return len > 0 ? Vec3(n / len) : Vec3::Zero();
}

void Mesh::Bounds(Vec3* lo, Vec3* hi) const {
  if (vertices.empty()) {
    *lo = *hi = Vec3::Zero();
    return;
  }
  *lo = *hi = vertices[0];
  for (const Vec3& v : vertices) {
    *lo = lo->cwiseMin(v);
    *hi = hi->cwiseMax(v);
  }
}

// ---- ear clipping ----------------------------------------------------------
namespace {

double Cross2(const Vec2& o, const Vec2& a, const Vec2& b) {
  return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
}

bool InTriangle(const Vec2& p, const Vec2& a, const Vec2& b, const Vec2& c) {
  // Closed triangle test for a counter-clockwise (a, b, c).
  return Cross2(a, b, p) >= 0 && Cross2(b, c, p) >= 0 && Cross2(c, a, p) >= 0;
}

}  // namespace

std::vector<std::array<int, 3>> TriangulatePolygon(const std::vector<Vec3>& polygon) {
  std::vector<std::array<int, 3>> out;
  const int n = static_cast<int>(polygon.size());
  if (n < 3) return out;
  // Newell's normal: robust for any planar polygon, convex or not.
  Vec3 normal = Vec3::Zero();
  for (int i = 0; i < n; ++i) {
    const Vec3& a = polygon[i];
    const Vec3& b = polygon[(i + 1) % n];
    normal += Vec3((a.y() - b.y()) * (a.z() + b.z()), (a.z() - b.z()) * (a.x() + b.x()),
                   (a.x() - b.x()) * (a.y() + b.y()));
  }
  const double area2 = normal.norm();
  if (!(area2 > 1e-12)) return out;
  normal /= area2;
  if (n == 3) return {{0, 1, 2}};
  // In-plane axes so that the polygon is counter-clockwise in 2D.
  const Vec3 helper = std::abs(normal.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
  const Vec3 ex = normal.cross(helper).normalized();
  const Vec3 ey = normal.cross(ex);
  std::vector<Vec2> p(n);
  for (int i = 0; i < n; ++i) p[i] = Vec2((polygon[i] - polygon[0]).dot(ex), (polygon[i] - polygon[0]).dot(ey));
  std::vector<int> idx(n);
  for (int i = 0; i < n; ++i) idx[i] = i;
  const double eps = 1e-12 * area2;
  int guard = 0;
  while (idx.size() > 3 && guard < 4 * n * n) {
    ++guard;
    bool clipped = false;
    const int m = static_cast<int>(idx.size());
    for (int k = 0; k < m; ++k) {
      const int ia = idx[(k + m - 1) % m], ib = idx[k], ic = idx[(k + 1) % m];
      if (Cross2(p[ia], p[ib], p[ic]) <= eps) continue;  // reflex or collinear: not an ear
      bool contains = false;
      for (int j = 0; j < m && !contains; ++j) {
        const int q = idx[j];
        if (q == ia || q == ib || q == ic) continue;
        if (p[q] == p[ia] || p[q] == p[ib] || p[q] == p[ic]) continue;
        contains = InTriangle(p[q], p[ia], p[ib], p[ic]);
      }
      if (contains) continue;
      out.push_back({ia, ib, ic});
      idx.erase(idx.begin() + k);
      clipped = true;
      break;
    }
    if (!clipped) {
      // Only collinear vertices remain as candidates: drop one (zero-area ear).
      bool dropped = false;
      for (int k = 0; k < m; ++k) {
        const int ia = idx[(k + m - 1) % m], ib = idx[k], ic = idx[(k + 1) % m];
        if (std::abs(Cross2(p[ia], p[ib], p[ic])) <= eps) {
          idx.erase(idx.begin() + k);
          dropped = true;
          break;
        }
      }
      if (!dropped) return {};  // self-intersecting: give up
    }
  }
  if (idx.size() == 3 && Cross2(p[idx[0]], p[idx[1]], p[idx[2]]) > eps) out.push_back({idx[0], idx[1], idx[2]});
  return out;
}

// ---- OBJ -------------------------------------------------------------------
namespace {

bool ParseDouble(const std::string& s, double* v) {
  const char* b = s.data();
  const char* e = b + s.size();
  auto r = std::from_chars(b, e, *v);
  return r.ec == std::errc() && r.ptr == e && std::isfinite(*v);
}

bool ParseInt(const std::string& s, long long* v) {
  const char* b = s.data();
  const char* e = b + s.size();
  auto r = std::from_chars(b, e, *v);
  return r.ec == std::errc() && r.ptr == e;
}

}  // namespace

Mesh ParseObj(const std::string& text, const std::string& name) {
  Mesh mesh;
  int object_id = 0;
  bool object_used = false;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream ls(line);
    std::string tag;
    if (!(ls >> tag)) continue;
    if (tag == "v") {
      std::string f[3];
      if (!(ls >> f[0] >> f[1] >> f[2])) throw InputError(name, line_no, 0, "vertex needs 3 coordinates");
      Vec3 p;
      for (int i = 0; i < 3; ++i)
        if (!ParseDouble(f[i], &p[i])) throw InputError(name, line_no, 0, "'" + f[i] + "' is not a finite number");
      mesh.vertices.push_back(p);
    } else if (tag == "f") {
      std::vector<int> face;
      std::string token;
      while (ls >> token) {
        const std::string vs = token.substr(0, token.find('/'));
        long long k = 0;
        if (!ParseInt(vs, &k) || k == 0)
          throw InputError(name, line_no, 0, "face index '" + token + "' is not a non-zero integer");
        const long long nv = static_cast<long long>(mesh.vertices.size());
        const long long i = k > 0 ? k - 1 : nv + k;
        if (i < 0 || i >= nv)
          throw InputError(name, line_no, 0,
                           "face index " + std::to_string(k) + " refers to a missing vertex (" + std::to_string(nv) +
                               " defined so far)");
        face.push_back(static_cast<int>(i));
      }
      if (face.size() < 3) throw InputError(name, line_no, 0, "face has fewer than 3 vertices");
      object_used = true;
      if (face.size() == 3) {
        mesh.AddTriangle(face[0], face[1], face[2], 0, object_id);
        continue;
      }
      std::vector<Vec3> poly;
      for (int i : face) poly.push_back(mesh.vertices[i]);
      const auto tris = TriangulatePolygon(poly);
      if (tris.empty()) throw InputError(name, line_no, 0, "degenerate or self-intersecting polygon face");
      for (const auto& t : tris) mesh.AddTriangle(face[t[0]], face[t[1]], face[t[2]], 0, object_id);
    } else if (tag == "o" || tag == "g") {
      if (object_used) {
        ++object_id;
        object_used = false;
      }
    }
    // vt, vn, usemtl, mtllib, s, l, p: not needed for geometry.
  }
  return mesh;
}

Mesh ReadObj(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path, "cannot open the OBJ file");
  std::stringstream ss;
  ss << f.rdbuf();
  return ParseObj(ss.str(), path);
}

void WriteObj(const std::string& path, const Mesh& mesh, int decimals, const std::string& header_comment) {
  if (decimals < 3) decimals = 3;
  std::string s;
  s.reserve(mesh.vertices.size() * 40 + mesh.triangles.size() * 24);
  if (!header_comment.empty()) s += "# " + header_comment + "\n";
  char buf[160];
  for (const Vec3& v : mesh.vertices) {
    std::snprintf(buf, sizeof buf, "v %.*f %.*f %.*f\n", decimals, v.x(), decimals, v.y(), decimals, v.z());
    s += buf;
  }
  // Group faces by object id, objects in first-appearance order (stable).
  std::vector<int> order;
  std::map<int, std::vector<size_t>> by_object;
  for (size_t t = 0; t < mesh.triangles.size(); ++t) {
    const int o = t < mesh.object.size() ? mesh.object[t] : 0;
    auto [it, inserted] = by_object.try_emplace(o);
    if (inserted) order.push_back(o);
    it->second.push_back(t);
  }
  for (int o : order) {
    std::snprintf(buf, sizeof buf, "o object_%d\n", o);
    s += buf;
    for (size_t t : by_object[o]) {
      const auto& tri = mesh.triangles[t];
      std::snprintf(buf, sizeof buf, "f %d %d %d\n", tri[0] + 1, tri[1] + 1, tri[2] + 1);
      s += buf;
    }
  }
  WriteFileAtomic(path, s);
}

}  // namespace mavloc
