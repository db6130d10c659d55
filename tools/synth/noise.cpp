#include "tools/synth/noise.h"

#include <cmath>


namespace mavloc::synth {

namespace {

// One multiply-xorshift round per lattice point: the noise is evaluated
// several times per pixel, so the hash must be cheap (quality is ample here).
inline double Lattice2(int64_t i, int64_t j, uint32_t seed) {
  uint64_t h = static_cast<uint64_t>(i) * 0x9E3779B97F4A7C15ull ^ static_cast<uint64_t>(j) * 0xC2B2AE3D27D4EB4Full ^
               (static_cast<uint64_t>(seed) << 32 | seed) * 0x165667B19E3779F9ull;
  h ^= h >> 29;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 32;
  return static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
}
inline double Lattice3(int64_t i, int64_t j, int64_t k, uint32_t seed) {
  const uint64_t uk = static_cast<uint64_t>(k);
  return Lattice2(static_cast<int64_t>(static_cast<uint64_t>(i) ^ (uk * 0x2545F4914F6CDD1Dull)),
                  static_cast<int64_t>(static_cast<uint64_t>(j) + uk * 0x27D4EB2F165667C5ull), seed);
}
inline double Smooth(double t) { return t * t * (3 - 2 * t); }

}  // namespace

double CellHash(int64_t i, int64_t j, uint32_t seed) { return Lattice2(i, j, seed); }

double ValueNoise2(double x, double y, uint32_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int64_t i = static_cast<int64_t>(fx), j = static_cast<int64_t>(fy);
  const double tx = Smooth(x - fx), ty = Smooth(y - fy);
  const double a = Lattice2(i, j, seed), b = Lattice2(i + 1, j, seed);
  const double c = Lattice2(i, j + 1, seed), d = Lattice2(i + 1, j + 1, seed);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

double ValueNoise3(double x, double y, double z, uint32_t seed) {
  const double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
  const int64_t i = static_cast<int64_t>(fx), j = static_cast<int64_t>(fy), k = static_cast<int64_t>(fz);
  const double tx = Smooth(x - fx), ty = Smooth(y - fy), tz = Smooth(z - fz);
  double v[2];
  for (int dk = 0; dk < 2; ++dk) {
    const double a = Lattice3(i, j, k + dk, seed), b = Lattice3(i + 1, j, k + dk, seed);
    const double c = Lattice3(i, j + 1, k + dk, seed), d = Lattice3(i + 1, j + 1, k + dk, seed);
    const double ab = a + (b - a) * tx, cd = c + (d - c) * tx;
    v[dk] = ab + (cd - ab) * ty;
  }
  return v[0] + (v[1] - v[0]) * tz;
}

double Fbm2(double x, double y, uint32_t seed, int octaves) {
  double sum = 0, amp = 0.5, norm = 0;
  for (int o = 0; o < octaves; ++o) {
    sum += amp * ValueNoise2(x, y, seed + 977u * static_cast<uint32_t>(o));
    norm += amp;
    amp *= 0.5;
    // Rotate a little between octaves to hide the lattice.
    const double nx = 1.6 * x + 1.2 * y + 17.3, ny = -1.2 * x + 1.6 * y + 5.1;
    x = nx;
    y = ny;
  }
  return sum / norm;
}

double Fbm3(double x, double y, double z, uint32_t seed, int octaves) {
  double sum = 0, amp = 0.5, norm = 0;
  for (int o = 0; o < octaves; ++o) {
    sum += amp * ValueNoise3(x, y, z, seed + 977u * static_cast<uint32_t>(o));
    norm += amp;
    amp *= 0.5;
    x = 2.03 * x + 11.1;
    y = 2.01 * y + 3.7;
    z = 1.99 * z + 7.9;
  }
  return sum / norm;
}

}  // namespace mavloc::synth
