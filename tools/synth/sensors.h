// Sensor error models of mavloc-synth: the provider's panorama geotags (the
// seed's figures: 3.7 m and 1.9 deg mean error before refinement), and the
// drone's on-board sensors in an urban canyon: GPS with slowly varying biases
// of several metres, heights overestimated by 10 m or more and dropouts, a
// magnetometer heading with bias and noise, and an ultrasonic altimeter with
// a 6 m range (AR.Drone 2.0 sonar; beyond it the reading is empty).
#pragma once

#include <optional>
#include <vector>

#include "common/rotation.h"
#include "tools/synth/rng.h"

namespace mavloc::synth {

struct GeotagError {
  Vec3 position_m = Vec3::Zero();  // E, N, U
  YawPitchRoll angles;             // added to the true yaw/pitch/roll, degrees
};

// Errors along a capture path: AR(1)-correlated from one panorama to the next
// (correlation rho), Gaussian marginals whose standard deviations are scaled
// so that the mean 3D position error and the mean rotation angle hit the
// requested figures.
struct GeotagErrorModel {
  double sigma_h_m = 1, sigma_v_m = 0.4;  // per horizontal axis, vertical (shape; scaled)
  double sigma_yaw_deg = 1, sigma_pitch_deg = 0.5, sigma_roll_deg = 0.5;
  double rho = 0.6;

  // A model whose mean position error is mean_position_m and mean rotation
  // error (angle of the error rotation) mean_rotation_deg.
  static GeotagErrorModel Calibrated(double mean_position_m = 3.7, double mean_rotation_deg = 1.9);
  std::vector<GeotagError> Sample(int count, Rng& rng) const;
};

struct GpsModel {
  double bias_sigma_h_m = 4.0;   // stationary sigma of the horizontal bias (per axis)
  double bias_tau_s = 60;        // correlation time of the biases
  double height_bias_lo_m = 10, height_bias_hi_m = 18;  // urban canyon: heights too high
  double height_wander_m = 2.0;  // slow variation of the height bias
  double noise_h_m = 0.8, noise_v_m = 1.5;
  double dropouts_per_s = 1.0 / 40;
  double dropout_lo_s = 3, dropout_hi_s = 9;
  // GPS errors (E, N, U) at the given times, or nullopt during a dropout.
  std::vector<std::optional<Vec3>> Sample(const std::vector<double>& times_s, Rng& rng) const;
};

struct MagnetometerModel {
  double bias_lo_deg = 3, bias_hi_deg = 5;  // constant per flight, random sign
  double noise_deg = 2.5;
};

struct SonarModel {
  double range_m = 6.0;
  double noise_m = 0.03;
};

}  // namespace mavloc::synth
