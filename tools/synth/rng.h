// Deterministic randomness for the synthetic world, on the project's one
// generator (common/random.h, SplitMix64): stateless hashes, so that a random
// choice is a function of (seed, what, index) and never of thread order, and
// a small generator object for sequential draws.
#pragma once

#include <cmath>
#include <cstdint>

#include "common/random.h"

namespace mavloc::synth {

// The generator's output for state x (x is copied, nothing advances): a
// 64-bit mixing hash.
inline uint64_t Mix64(uint64_t x) { return RandomU64(x); }
inline uint64_t Hash(uint64_t a, uint64_t b) { return Mix64(a ^ Mix64(b)); }
inline uint64_t Hash(uint64_t a, uint64_t b, uint64_t c) { return Hash(Hash(a, b), c); }
inline uint64_t Hash(uint64_t a, uint64_t b, uint64_t c, uint64_t d) { return Hash(Hash(a, b, c), d); }
// Uniform in [0, 1) from a hash.
inline double Unit(uint64_t h) { return BitsToUniform01(h); }

class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(Mix64(seed)) {}
  uint64_t Next() { return RandomU64(state_); }
  double Uniform() { return RandomUniform01(state_); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  int Int(int lo, int hi_inclusive) {
    return lo + static_cast<int>(Next() % static_cast<uint64_t>(hi_inclusive - lo + 1));
  }
  bool Chance(double p) { return Uniform() < p; }
  // Standard normal (Box-Muller; one value per call, deterministic).
  double Normal() {
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }
  double Normal(double mean, double sigma) { return mean + sigma * Normal(); }

 private:
  uint64_t state_;
};

}  // namespace mavloc::synth
