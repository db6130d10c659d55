// A small deterministic random number generator for the whole project.
//
// Randomness is explicit state passed by reference (PoseLib style): a
// uint64_t seed-state that the caller owns. The same seed gives the same
// sequence on every platform (no std::*_distribution, whose output is
// implementation-defined), so RANSAC, Monte Carlo covariance and randomized
// tests are replayable bit for bit.
//
// Generator: SplitMix64 (Steele, Lea, Flood, "Fast splittable pseudorandom
// number generators", OOPSLA 2014), state advanced by a Weyl increment and
// the output mixed; passes BigCrush, period 2^64.
#pragma once

#include <cmath>
#include <cstdint>

namespace mavloc {

// Next 64 random bits; advances state.
inline uint64_t RandomU64(uint64_t& state) {
  state += 0x9E3779B97F4A7C15ull;
  uint64_t z = state;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// Uniform double in [0, 1) from the top 53 of 64 random bits.
inline double BitsToUniform01(uint64_t bits) { return static_cast<double>(bits >> 11) * (1.0 / 9007199254740992.0); }

// Uniform double in [0, 1) with 53 random bits.
inline double RandomUniform01(uint64_t& state) { return BitsToUniform01(RandomU64(state)); }

// Uniform double in [lo, hi).
inline double RandomUniform(uint64_t& state, double lo, double hi) {
  return lo + (hi - lo) * RandomUniform01(state);
}

// Uniform integer in [0, n), n >= 1. Lemire's multiply-shift; the bias is
// below n / 2^64, negligible for the sizes used here (n < 2^32).
inline uint32_t RandomIndex(uint64_t& state, uint32_t n) {
  const uint64_t r = RandomU64(state) >> 32;
  return static_cast<uint32_t>((r * static_cast<uint64_t>(n)) >> 32);
}

// Standard normal variate (Box-Muller; one of the pair is discarded so that
// the state alone determines the sequence).
inline double RandomGaussian(uint64_t& state) {
  double u1 = RandomUniform01(state);
  if (u1 < 1e-300) u1 = 1e-300;
  const double u2 = RandomUniform01(state);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586476925 * u2);
}

}  // namespace mavloc
