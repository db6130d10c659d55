#include "tools/synth/shading.h"

#include <algorithm>
#include <cmath>

#include "tools/synth/noise.h"
#include "tools/synth/rng.h"

namespace mavloc::synth {

namespace {

inline double Frac(double x) { return x - std::floor(x); }
inline double Clamp01(double x) { return std::clamp(x, 0.0, 1.0); }
inline Vec3 Mix(const Vec3& a, const Vec3& b, double t) { return a + (b - a) * t; }
inline double SmoothStep(double e0, double e1, double x) {
  const double t = Clamp01((x - e0) / (e1 - e0));
  return t * t * (3 - 2 * t);
}

// Share of the interval [x - w/2, x + w/2] (cell units) that lies in the
// bands [k, k + band) of a unit-period pattern: the exact box filter of a
// pixel footprint w over mortar joints and slats. Point sampling them
// instead aliases into moire wherever a joint is thinner than a pixel, which
// a real camera (whose pixels integrate light) never shows.
double BandCoverage(double x, double w, double band) {
  auto integral = [band](double v) { return std::floor(v) * band + std::min(Frac(v), band); };
  if (w < 1e-9) return Frac(x) < band ? 1.0 : 0.0;
  return Clamp01((integral(x + w / 2) - integral(x - w / 2)) / w);
}

// Shop-sign colours: set A and set B differ for most shops (changed signs).
Vec3 SignColour(uint64_t h) {
  static const double c[][3] = {{0.75, 0.10, 0.08}, {0.08, 0.22, 0.55}, {0.10, 0.45, 0.20}, {0.90, 0.75, 0.10},
                                {0.10, 0.10, 0.12}, {0.92, 0.92, 0.90}, {0.55, 0.10, 0.45}, {0.90, 0.45, 0.10}};
  const auto& x = c[h % 8];
  return Vec3(x[0], x[1], x[2]);
}

constexpr int kToneLutSize = 8192;
constexpr double kToneLutMax = 2.0;  // linear values above map to 255 anyway

}  // namespace

Vec3 Appearance::SunDirection(double azimuth_deg, double elevation_deg) {
  const double az = DegToRad(azimuth_deg), el = DegToRad(elevation_deg);
  return Vec3(std::sin(az) * std::cos(el), std::cos(az) * std::cos(el), std::sin(el));
}

Appearance Appearance::ConditionA(uint64_t seed) {
  Appearance a;
  a.condition = 0;
  Rng rng(Hash(seed, 0xA));
  a.sun_dir = SunDirection(rng.Uniform(95, 115), rng.Uniform(32, 42));
  a.sun_rgb = Vec3(1.05, 0.98, 0.86);
  a.ambient_rgb = Vec3(0.30, 0.34, 0.42);
  a.zenith_rgb = Vec3(0.16, 0.34, 0.72);
  a.horizon_rgb = Vec3(0.70, 0.78, 0.88);
  a.cloud_cover = rng.Uniform(0.25, 0.4);
  a.haze_m = 2500;
  a.exposure = 1.0;
  a.cloud_seed = static_cast<uint32_t>(rng.Next());
  return a;
}

Appearance Appearance::ConditionB(uint64_t seed) {
  Appearance a;
  a.condition = 1;
  Rng rng(Hash(seed, 0xB));
  a.sun_dir = SunDirection(rng.Uniform(225, 245), rng.Uniform(16, 24));
  a.sun_rgb = Vec3(0.58, 0.47, 0.36);
  a.ambient_rgb = Vec3(0.50, 0.50, 0.53);
  a.zenith_rgb = Vec3(0.50, 0.54, 0.60);
  a.horizon_rgb = Vec3(0.80, 0.79, 0.78);
  a.cloud_cover = rng.Uniform(0.7, 0.85);
  a.haze_m = 900;
  a.exposure = 1.05;
  a.cloud_seed = static_cast<uint32_t>(rng.Next());
  return a;
}

Shader::Shader(const City& city, const RayCaster& world, const Appearance& appearance)
    : city_(city), caster_(world), mesh_(city.world(appearance.condition)), app_(appearance) {
  tone_lut_.resize(kToneLutSize);
  for (int i = 0; i < kToneLutSize; ++i) {
    double x = i * (kToneLutMax / (kToneLutSize - 1));
    // Soft shoulder above 0.8 so that bright sky keeps some texture.
    if (x > 0.8) x = 0.8 + 0.2 * (1 - std::exp(-(x - 0.8) / 0.2));
    tone_lut_[i] = 255.0 * std::pow(std::min(x, 1.0), 1 / 2.2);
  }
}

double Shader::ToneMap(double x) const {
  // Table lookup: the curve is evaluated for every pixel of every image.
  const double f = std::clamp(x * app_.exposure, 0.0, kToneLutMax) * ((kToneLutSize - 1) / kToneLutMax);
  const int i = static_cast<int>(f);
  if (i >= kToneLutSize - 1) return tone_lut_.back();
  return tone_lut_[i] + (tone_lut_[i + 1] - tone_lut_[i]) * (f - i);
}

Vec3 Shader::Sky(const Vec3& d) const {
  const double up = d.z();
  if (up < 0) {
    // Below the horizon with nothing hit (beyond the skirt): haze.
    return app_.horizon_rgb * 0.8;
  }
  Vec3 c = Mix(app_.horizon_rgb, app_.zenith_rgb, std::sqrt(up));
  const double sd = std::max(0.0, d.dot(app_.sun_dir));
  const double sd2 = sd * sd, sd4 = sd2 * sd2, sd12 = sd4 * sd4 * sd4;
  const double disk = sd > 0.996 ? std::pow(sd, 2000) : 0.0;
  c += app_.sun_rgb.cwiseProduct(Vec3(1, 0.9, 0.7)) * (0.35 * sd12 + 4.0 * disk);
  // Clouds on a plane 1 km up.
  if (up > 0.01) {
    const double k = 1000.0 / up;
    const double x = d.x() * k / 900.0, y = d.y() * k / 900.0;
    const double f = Fbm2(x, y, app_.cloud_seed, 4);
    const double cover = SmoothStep(1.0 - app_.cloud_cover - 0.05, 1.0 - app_.cloud_cover + 0.25, f);
    const double fade = SmoothStep(0.01, 0.12, up);
    const double shade = 0.75 + 0.35 * Fbm2(x * 3.1, y * 3.1, app_.cloud_seed + 5, 2);
    const Vec3 cloud = (app_.condition == 0 ? Vec3(0.95, 0.95, 0.96) : Vec3(0.72, 0.72, 0.74)) * shade +
                       app_.sun_rgb * 0.15 * (sd4 * sd2);
    c = Mix(c, cloud, cover * fade);
  }
  return c;
}

bool Shader::SunVisible(const Vec3& p, const Vec3& n) const {
  return !caster_.Occluded(p + n * 0.02, app_.sun_dir, 0.0, 5000.0);
}

Vec3 Shader::Lit(const Vec3& albedo, const Vec3& p, const Vec3& n, double ao, bool shadow_ray,
                 double extra_shadow) const {
  const double sky = 0.6 + 0.4 * n.z();
  Vec3 light = app_.ambient_rgb * (sky * ao) + Vec3(0.16, 0.15, 0.13) * (0.5 - 0.5 * n.z()) * ao;
  const double ndl = n.dot(app_.sun_dir);
  if (ndl > 0 && extra_shadow > 0) {
    const double vis = shadow_ray ? (SunVisible(p, n) ? 1.0 : 0.0) : 1.0;
    light += app_.sun_rgb * (ndl * vis * extra_shadow);
  }
  return albedo.cwiseProduct(light);
}

Vec3 Shader::Trace(const Vec3& o, const Vec3& d, int depth, double pixel_angle) const {
  const RayHit h = caster_.Cast(o, d, 0.0, 6000.0);
  if (!h.hit) return Sky(d);
  const Vec3 p = o + d * h.distance_m;
  Vec3 n = h.normal;
  if (n.dot(d) > 0) n = -n;
  const double footprint = h.distance_m * pixel_angle / std::max(0.25, -n.dot(d));
  const Surface& s = city_.surfaces()[mesh_.material[h.triangle]];
  Vec3 c;
  const uint32_t cond = static_cast<uint32_t>(app_.condition);
  switch (s.kind) {
    case SurfaceKind::kWall:
      c = ShadeWall(s, p, d, n, depth, footprint);
      break;
    case SurfaceKind::kRoof:
      c = Lit(ShadeRoof(s, p, n, footprint), p, n, 1.0, true);
      break;
    case SurfaceKind::kGround: {
      double ao = 1;
      const Vec3 alb = ShadeGround(p, n, &ao);
      c = Lit(alb, p, n, ao, true);
      break;
    }
    case SurfaceKind::kCrown: {
      const double f = Fbm3(p.x() * 2.2, p.y() * 2.2, p.z() * 2.2, s.seed, 3);
      const Vec3 alb = s.rgb * (0.45 + 1.1 * f);
      c = Lit(alb, p, n, 0.8, true);
      break;
    }
    case SurfaceKind::kSign: {
      const Vec3 bg = SignColour(Hash(s.seed, cond * 0x51 + (Unit(s.seed) < 0.25 ? 0 : cond)));
      const double letters = ValueNoise2(p.z() * 9.0, (p.x() + p.y()) * 5.0, s.seed + cond) > 0.55 ? 1.0 : 0.0;
      c = Lit(Mix(bg, Vec3(0.95, 0.95, 0.92) - bg * 0.8, letters * 0.8), p, n, 1.0, true);
      break;
    }
    case SurfaceKind::kAwning: {
      const double stripe = Frac((p - s.origin).dot(s.u_axis) / 0.6) < 0.5 ? 1.0 : 0.55;
      c = Lit(s.rgb * stripe, p, n, 1.0, true);
      break;
    }
    case SurfaceKind::kCarBody: {
      const double fres = 0.06 + 0.3 * std::pow(1 - std::abs(n.dot(d)), 5);
      const Vec3 r = d - 2 * d.dot(n) * n;
      c = Lit(s.rgb, p, n, 0.9, true) * (1 - fres) + Sky(r) * fres;
      break;
    }
    case SurfaceKind::kCarGlass: {
      const Vec3 r = d - 2 * d.dot(n) * n;
      c = Vec3(0.03, 0.035, 0.04) + Sky(r) * 0.25;
      break;
    }
    case SurfaceKind::kRailing: {
      // Vertical bars with gaps that show what is behind (dark balcony).
      const double bar = Frac((p - s.origin).dot(s.u_axis) / 0.12);
      const double top = std::abs(Frac(p.z() / 1.0) - 0.0) < 0.05 ? 1.0 : 0.0;
      const Vec3 alb = (bar < 0.35 || top > 0) ? s.rgb : Vec3(s.rgb * 0.25 + Vec3(0.04, 0.04, 0.04));
      c = Lit(alb, p, n, 0.9, true);
      break;
    }
    case SurfaceKind::kBalcony: {
      const double f = 0.9 + 0.2 * ValueNoise3(p.x() * 4, p.y() * 4, p.z() * 4, s.seed);
      c = Lit(s.rgb * f, p, n, 0.9, true);
      break;
    }
    default: {
      const double f = 0.85 + 0.3 * ValueNoise3(p.x() * 6, p.y() * 6, p.z() * 6, s.seed + 3);
      c = Lit(s.rgb * f, p, n, 0.85, true);
      break;
    }
  }
  // Aerial perspective.
  const double haze = 1 - std::exp(-h.distance_m / app_.haze_m);
  return Mix(c, app_.horizon_rgb, haze);
}

Vec3 Shader::ShadeRoof(const Surface& s, const Vec3& p, const Vec3& n, double footprint) const {
  const Vec3 q = p - s.origin;
  const double u = q.dot(s.u_axis), v = q.dot(s.v_axis);
  const Building& b = city_.buildings()[s.building];
  if (b.roof == RoofType::kFlat) {
    const double g = 0.8 + 0.35 * Fbm2(u * 1.3, v * 1.3, s.seed, 4) + 0.1 * ValueNoise2(u * 20, v * 20, s.seed + 1);
    return s.rgb * g;
  }
  (void)n;
  const double row_h = 0.33, tile_w = 0.25;
  const double rv = v / row_h;
  const int64_t row = static_cast<int64_t>(std::floor(rv));
  const double fv = rv - row;
  const double ru = u / tile_w + 0.5 * (row & 1);
  const int64_t col = static_cast<int64_t>(std::floor(ru));
  const double fu = ru - col;
  double shade = 0.62 + 0.38 * fv;  // each row's lower edge overlaps the next: a dark line
  if (fu < 0.06) shade *= 0.75;
  double tile_var = 0.85 + 0.3 * CellHash(row, col, s.seed);
  const double blur = SmoothStep(0.06, 0.25, footprint);  // rows finer than a pixel: their mean
  shade = shade + (0.79 - shade) * blur;
  tile_var = tile_var + (1.0 - tile_var) * blur;
  const double dirt = 0.8 + 0.3 * Fbm2(u * 0.4, v * 0.6, s.seed + 9, 3);
  return s.rgb * (shade * tile_var * dirt);
}

Vec3 Shader::ShadeGround(const Vec3& p, const Vec3& n, double* ao) const {
  (void)n;
  const GroundInfo g = city_.Ground(Vec2(p.x(), p.y()));
  const bool autumn = app_.condition == 1;
  *ao = 1;
  const double fine = ValueNoise2(p.x() * 9.0, p.y() * 9.0, 11);
  switch (g.kind) {
    case GroundInfo::kRoad: {
      double grey = 0.20 + 0.05 * Fbm2(p.x() * 0.35, p.y() * 0.35, 21, 4) + 0.04 * fine;
      // Repair patches.
      if (Fbm2(p.x() * 0.08, p.y() * 0.08, 23, 3) > 0.68) grey *= 0.8;
      if (autumn) grey *= 0.85;
      Vec3 c = Vec3(grey, grey, grey * 1.03);
      if (!g.intersection) {
        const double w_edge = g.width_m / 2 - (g.width_m >= 14 ? 3.0 : 2.4);
        const double wear = 0.75 + 0.25 * ValueNoise2(p.x() * 3, p.y() * 3, 29);
        const bool centre_dash = std::abs(g.across_m) < 0.07 && Frac(g.along_m / 9.0) < 0.36 && g.to_crossing_m > 3;
        const bool zebra = g.to_crossing_m > 0.6 && g.to_crossing_m < 3.8 && Frac((g.across_m + 50.0) / 1.1) < 0.5 &&
                           std::abs(g.across_m) < w_edge - 0.3;
        const bool edge_line = g.width_m >= 13 && std::abs(std::abs(g.across_m) - (w_edge - 2.2)) < 0.06 &&
                               Frac(g.along_m / 6.0) < 0.5 && g.to_crossing_m > 3;
        if (centre_dash || zebra || edge_line) c = Mix(c, Vec3(0.78, 0.78, 0.74), wear);
      }
      return c;
    }
    case GroundInfo::kCurb:
      return Vec3(0.46, 0.46, 0.45) * (0.9 + 0.2 * fine);
    case GroundInfo::kSidewalk: {
      const Vec2 en(p.x(), p.y());
      const Vec2 ab = city_.LocalFromWorld(en);
      const double ja = Frac(ab.x() / 0.6), jb = Frac(ab.y() / 0.6);
      const int64_t ia = static_cast<int64_t>(std::floor(ab.x() / 0.6)), ib = static_cast<int64_t>(std::floor(ab.y() / 0.6));
      double v = 0.50 + 0.08 * CellHash(ia, ib, 31) + 0.04 * fine;
      if (ja < 0.03 || jb < 0.03) v *= 0.75;
      Vec3 c(v, v * 0.98, v * 0.94);
      if (autumn && Fbm2(p.x() * 1.5, p.y() * 1.5, 37, 3) > 0.62) c = Vec3(0.42, 0.26, 0.10);  // fallen leaves
      const double to_facade = g.width_m / 2 - std::abs(g.across_m);
      *ao = 1 - 0.3 * std::exp(-to_facade / 0.6);
      return c;
    }
    case GroundInfo::kCourtyard:
    default: {
      const double f = Fbm2(p.x() * 0.5, p.y() * 0.5, 41, 4);
      const Vec3 grass = autumn ? Vec3(0.30, 0.28, 0.14) : Vec3(0.18, 0.30, 0.10);
      const Vec3 gravel(0.45, 0.42, 0.38);
      return Mix(grass, gravel, SmoothStep(0.45, 0.6, f)) * (0.85 + 0.3 * fine);
    }
  }
}

Vec3 Shader::Glass(const Vec3& p, const Vec3& d, const Vec3& n, uint64_t wh, int depth) const {
  const double cosi = std::abs(d.dot(n));
  const double fres = 0.05 + 0.6 * std::pow(1 - cosi, 5);
  // Interior: dark rooms, some curtains, some lit, per window.
  const double k = Unit(wh);
  Vec3 interior = Vec3(0.035, 0.035, 0.04) * (0.6 + Unit(Hash(wh, 1)));
  if (k < 0.3) interior = Vec3(0.45, 0.42, 0.36) * (0.5 + 0.5 * Unit(Hash(wh, 2)));  // curtains
  const Vec3 r = d - 2 * d.dot(n) * n;
  const Vec3 refl = depth == 0 ? Trace(p + n * 0.01, r, depth + 1, 0.0) : Sky(r);
  // Glass is tinted and reflects more than its Fresnel term suggests (coatings).
  return interior * (1 - fres) + refl * (0.18 + fres);
}

Vec3 Shader::ShadeWall(const Surface& s, const Vec3& p, const Vec3& d, const Vec3& n, int depth,
                        double footprint) const {
  const Building& b = city_.Look(s.building, app_.condition);
  const Vec3 q = p - s.origin;
  const double sm = q.dot(s.u_axis);
  const double t = p.z() - b.z_ground;
  const double eave = b.z_eave - b.z_ground;
  const uint32_t seed = b.seed;
  const uint32_t cond = static_cast<uint32_t>(app_.condition);
  const double fine = ValueNoise2(sm * 7.0, t * 7.0, seed + 3);
  // ---- base material -----------------------------------------------------
  auto base_material = [&](double su, double tv) -> Vec3 {
    switch (b.material) {
      case FacadeMaterial::kStone: {
        const double course = 0.46;
        const int64_t row = static_cast<int64_t>(std::floor(tv / course));
        const double bl = 1.15;
        const double uu = su / bl + 0.47 * (row % 3);
        const int64_t col = static_cast<int64_t>(std::floor(uu));
        const double cell_blur = SmoothStep(0.25, 1.0, footprint / course);
        double v = 0.86 + 0.26 * (CellHash(row, col, seed) * (1 - cell_blur) + 0.5 * cell_blur) + 0.08 * fine;
        const double joint = 1 - (1 - BandCoverage(tv / course, footprint / course, 0.04)) *
                                     (1 - BandCoverage(uu, footprint / bl, 0.025));
        v *= 1 - 0.3 * joint;
        return b.wall_rgb * v;
      }
      case FacadeMaterial::kBrick: {
        const double bh = 0.075, bw = 0.25;
        const int64_t row = static_cast<int64_t>(std::floor(tv / bh));
        const double uu = su / bw + 0.5 * (row & 1);
        const int64_t col = static_cast<int64_t>(std::floor(uu));
        // Box-filtered over the pixel footprint: mortar coverage exactly,
        // brick-to-brick variation fading to its mean as a pixel spans bricks.
        const Vec3 mortar(0.62, 0.60, 0.56);
        const double joint = 1 - (1 - BandCoverage(tv / bh, footprint / bh, 0.16)) *
                                     (1 - BandCoverage(uu, footprint / bw, 0.05));
        const double cell_blur = SmoothStep(0.3, 1.2, footprint / bh);
        const double cell = 0.8 + 0.35 * (CellHash(row, col, seed) * (1 - cell_blur) + 0.5 * cell_blur);
        return Mix(Vec3(b.wall_rgb * cell), Vec3(mortar * (0.9 + 0.1 * fine)), joint);
      }
      case FacadeMaterial::kPlaster:
      default: {
        const double blot = Fbm2(su * 0.8, tv * 0.8, seed, 4);
        const double streak = Fbm2(su * 2.5, tv * 0.15, seed + 1, 3);
        return b.wall_rgb * (0.86 + 0.18 * blot - 0.1 * std::max(0.0, streak - 0.55) + 0.05 * fine);
      }
    }
  };
  const double ao = 1 - 0.35 * std::exp(-std::max(0.0, t) / 0.7);
  // Above the eaves (gable triangle): plain wall.
  if (t > eave) return Lit(base_material(sm, t), p, n, 1.0, true);
  // Cornice under the eaves: a band of trim, darker at its underside.
  if (t > eave - 0.45) {
    const double under = SmoothStep(eave - 0.45, eave - 0.3, t);
    return Lit(b.trim_rgb * (0.55 + 0.4 * under), p, n, 1.0, true);
  }
  const bool windows = b.wall_windows[s.wall];
  const double len = s.length_m;
  const double spacing = b.window_spacing_m;
  const int ncols = std::max(1, static_cast<int>((len - 1.0) / spacing));
  const double margin = (len - ncols * spacing) / 2;
  const int col = static_cast<int>(std::floor((sm - margin) / spacing));
  const bool in_col = col >= 0 && col < ncols;
  const double sc = sm - margin - (col + 0.5) * spacing;  // from the column centre
  const double gf = b.ground_floor_m;
  // Plinth.
  if (t < 0.35) return Lit(Vec3(0.38, 0.37, 0.35) * (0.9 + 0.2 * fine), p, n, ao, true);
  // Window opening in wall coordinates: |sc| < half_w, lo < t < hi; returns the recess shade.
  auto opening = [&](double half_w, double lo, double hi, uint64_t wh, bool door) -> Vec3 {
    const double cosi = std::max(1e-3, -d.dot(n));
    const double r = b.recess_m;
    const Vec3 qb = p + d * (r / cosi);  // where the ray meets the back plane
    const double sb = (qb - s.origin).dot(s.u_axis) - margin - (col + 0.5) * spacing;
    const double tb = qb.z() - b.z_ground;
    const bool inside = std::abs(sb) < half_w && tb > lo && tb < hi;
    // Sun through the opening: the reveals shadow part of the back plane.
    double lit = 1;
    const double sn = app_.sun_dir.dot(n);
    if (sn <= 0) {
      lit = 0;
    } else {
      const Vec3 qe = qb + app_.sun_dir * (r / sn);
      const double se = (qe - s.origin).dot(s.u_axis) - margin - (col + 0.5) * spacing;
      const double te = qe.z() - b.z_ground;
      if (!(std::abs(se) < half_w && te > lo && te < hi)) lit = 0;
    }
    if (!inside) {
      // The reveal: wall colour, partly in shadow.
      return Lit(b.trim_rgb * 0.7, p, n, 0.7, true, 0.35);
    }
    const double fw = 0.07;
    const double rel_t = tb - lo, h = hi - lo;
    const bool frame = std::abs(sb) > half_w - fw || rel_t < fw || rel_t > h - fw ||
                       (!door && std::abs(sb) < 0.035) ||
                       (!door && std::abs(rel_t - 0.68 * h) < 0.035);
    if (door) {
      if (frame) return Lit(b.frame_rgb * 0.8, qb, n, 0.8, true, lit);
      const double panel = (std::abs(sb) < half_w - 0.2 && Frac(rel_t / 0.7) > 0.12) ? 1.0 : 0.8;
      return Lit(Vec3(0.30, 0.20, 0.12) * panel, qb, n, 0.8, true, lit);
    }
    if (frame) return Lit(b.frame_rgb, qb, n, 0.85, true, lit);
    return Glass(qb, d, n, wh, depth);
  };
  // ---- ground floor --------------------------------------------------------
  if (t < gf) {
    if (!windows) return Lit(base_material(sm, t), p, n, ao, true);
    const int door_col = static_cast<int>(Unit(Hash(seed, 77, s.wall)) * ncols);
    if (b.shop && s.wall == 0) {
      // Sign band across the shop front; colours change with the condition.
      if (t > gf - 1.0 && t < gf - 0.25 && sm > 0.3 && sm < len - 0.3) {
        const uint64_t shop = Hash(seed, static_cast<uint64_t>(std::floor(sm / std::max(4.0, len / 2))));
        const uint32_t set = Unit(Hash(shop, 5)) < 0.25 ? 0u : cond;  // a quarter of the shops keep their sign
        const Vec3 bg = SignColour(Hash(shop, 11 + set));
        const double lt = (t - (gf - 1.0)) / 0.75;
        const double letter = (lt > 0.22 && lt < 0.78 && ValueNoise2(sm * 4.0, lt * 2.0, seed + set * 13) > 0.5) ? 1 : 0;
        const Vec3 ink = bg.sum() > 1.5 ? Vec3(0.1, 0.1, 0.12) : Vec3(0.95, 0.93, 0.88);
        return Lit(Mix(bg, ink, letter), p, n, 1.0, true);
      }
      if (in_col && t < gf - 1.1) {
        if (col == door_col && std::abs(sc) < 0.8 && t < 2.5) return opening(0.8, 0.35, 2.5, Hash(seed, col, 99), false);
        if (std::abs(sc) < spacing / 2 - 0.3 && t > 0.55) return opening(spacing / 2 - 0.3, 0.55, gf - 1.1, Hash(seed, col, 98), false);
      }
      return Lit(b.trim_rgb * (0.75 + 0.1 * fine), p, n, ao, true);
    }
    if (in_col && col == door_col && std::abs(sc) < 0.65 && t < 2.45) return opening(0.65, 0.35, 2.45, 0, true);
    if (in_col && std::abs(sc) < b.window_w_m / 2 && t > 1.1 && t < 1.1 + std::min(b.window_h_m, gf - 1.6))
      return opening(b.window_w_m / 2, 1.1, 1.1 + std::min(b.window_h_m, gf - 1.6), Hash(seed, col, 97), false);
    if (b.stone_base) {
      const double course = 0.5;
      const int64_t row = static_cast<int64_t>(std::floor(t / course));
      const double uu = sm / 1.4 + 0.5 * (row & 1);
      double v = 0.9 + 0.15 * CellHash(row, static_cast<int64_t>(std::floor(uu)), seed + 5);
      const double joint = 1 - (1 - BandCoverage(t / course, footprint / course, 0.08)) *
                                   (1 - BandCoverage(uu, footprint / 1.4, 0.04));
      v *= 1 - 0.35 * joint;  // rusticated joints
      return Lit(Vec3(0.66, 0.63, 0.57) * v, p, n, ao, true);
    }
    return Lit(base_material(sm, t), p, n, ao, true);
  }
  // ---- upper floors ----------------------------------------------------------
  const double tf_all = t - gf;
  const int floor_i = static_cast<int>(std::floor(tf_all / b.floor_m));
  const double tf = tf_all - floor_i * b.floor_m;
  if (b.material != FacadeMaterial::kBrick && tf < 0.16 && floor_i == 0)
    return Lit(b.trim_rgb * (0.85 + 0.1 * fine), p, n, 1.0, true);  // string course above the ground floor
  if (windows && in_col) {
    const double lo = 0.85, hi = 0.85 + b.window_h_m;
    const double floor_base = gf + floor_i * b.floor_m;
    if (floor_base + hi < eave - 0.5) {
      const double hw = b.window_w_m / 2;
      if (std::abs(sc) < hw && tf > lo && tf < hi)
        return opening(hw, floor_base + lo, floor_base + hi, Hash(seed, col * 131 + floor_i, s.wall), false);
      // Surround and sill.
      if (std::abs(sc) < hw + 0.12 && tf > lo - 0.12 && tf < hi + 0.12 && b.material == FacadeMaterial::kPlaster)
        return Lit(b.trim_rgb * (0.95 + 0.05 * fine), p, n, 1.0, true);
      if (std::abs(sc) < hw + 0.18 && tf > lo - 0.16 && tf <= lo - 0.04)
        return Lit(Vec3(0.72, 0.70, 0.66) * (0.9 + 0.1 * fine), p, n, 1.0, true);
      if (b.shutters && std::abs(sc) >= hw + 0.12 && std::abs(sc) < hw * 2 + 0.12 && tf > lo && tf < hi) {
        const double slat = 1.0 - 0.25 * BandCoverage((tf - lo) / 0.06, footprint / 0.06, 0.35);
        return Lit(b.shutter_rgb * slat, p, n, 1.0, true);
      }
    }
  }
  return Lit(base_material(sm, t), p, n, ao, true);
}

}  // namespace mavloc::synth
