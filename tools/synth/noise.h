// Procedural noise for textures: hashed value noise with smooth
// interpolation and its fractal sum (fBm). Pure functions of position and a
// seed, so any pixel can be shaded by any thread with the same result.
#pragma once

#include <cstdint>

namespace mavloc::synth {

// Smooth value noise in [0, 1], lattice spacing 1.
double ValueNoise2(double x, double y, uint32_t seed);
double ValueNoise3(double x, double y, double z, uint32_t seed);
// Fractal sum of `octaves` value-noise layers (gain 0.5, lacunarity 2), in [0, 1].
double Fbm2(double x, double y, uint32_t seed, int octaves = 4);
double Fbm3(double x, double y, double z, uint32_t seed, int octaves = 4);
// Hash of an integer lattice cell to [0, 1).
double CellHash(int64_t i, int64_t j, uint32_t seed);

}  // namespace mavloc::synth
