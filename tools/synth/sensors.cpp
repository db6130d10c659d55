#include "tools/synth/sensors.h"

#include <cmath>

namespace mavloc::synth {

namespace {

// Mean error figures of unit-shaped samples (a fixed internal seed: the
// calibration is the same for every dataset).
void MeanFigures(const GeotagErrorModel& m, double* mean_pos, double* mean_rot) {
  Rng rng(0x6E0DE5);
  const int n = 40000;
  double sp = 0, sr = 0;
  for (int i = 0; i < n; ++i) {
    const Vec3 e(rng.Normal() * m.sigma_h_m, rng.Normal() * m.sigma_h_m, rng.Normal() * m.sigma_v_m);
    sp += e.norm();
    const YawPitchRoll a{rng.Normal() * m.sigma_yaw_deg, rng.Normal() * m.sigma_pitch_deg,
                         rng.Normal() * m.sigma_roll_deg};
    sr += RotationAngleDeg(Mat3::Identity(), WorldFromBody(a));
  }
  *mean_pos = sp / n;
  *mean_rot = sr / n;
}

}  // namespace

GeotagErrorModel GeotagErrorModel::Calibrated(double mean_position_m, double mean_rotation_deg) {
  GeotagErrorModel m;  // shape: mostly horizontal, mostly yaw
  double mp = 0, mr = 0;
  MeanFigures(m, &mp, &mr);
  const double kp = mean_position_m / mp, kr = mean_rotation_deg / mr;
  m.sigma_h_m *= kp;
  m.sigma_v_m *= kp;
  m.sigma_yaw_deg *= kr;
  m.sigma_pitch_deg *= kr;
  m.sigma_roll_deg *= kr;
  return m;
}

std::vector<GeotagError> GeotagErrorModel::Sample(int count, Rng& rng) const {
  std::vector<GeotagError> out(std::max(0, count));
  const double innov = std::sqrt(1 - rho * rho);
  double z[6];
  for (double& v : z) v = rng.Normal();
  for (int i = 0; i < count; ++i) {
    if (i > 0)
      for (double& v : z) v = rho * v + innov * rng.Normal();
    out[i].position_m = Vec3(z[0] * sigma_h_m, z[1] * sigma_h_m, z[2] * sigma_v_m);
    out[i].angles = {z[3] * sigma_yaw_deg, z[4] * sigma_pitch_deg, z[5] * sigma_roll_deg};
  }
  return out;
}

std::vector<std::optional<Vec3>> GpsModel::Sample(const std::vector<double>& times_s, Rng& rng) const {
  std::vector<std::optional<Vec3>> out(times_s.size());
  double be = rng.Normal() * bias_sigma_h_m, bn = rng.Normal() * bias_sigma_h_m;
  const double hb0 = rng.Uniform(height_bias_lo_m, height_bias_hi_m);
  double hw = rng.Normal() * height_wander_m;
  double last_t = times_s.empty() ? 0 : times_s[0];
  double dropout_until = -1;
  for (size_t i = 0; i < times_s.size(); ++i) {
    const double t = times_s[i];
    const double dt = std::max(0.0, t - last_t);
    last_t = t;
    const double a = std::exp(-dt / bias_tau_s), q = std::sqrt(1 - a * a);
    be = a * be + q * bias_sigma_h_m * rng.Normal();
    bn = a * bn + q * bias_sigma_h_m * rng.Normal();
    hw = a * hw + q * height_wander_m * rng.Normal();
    const Vec3 e(be + noise_h_m * rng.Normal(), bn + noise_h_m * rng.Normal(), hb0 + hw + noise_v_m * rng.Normal());
    // A dropout starts with probability rate * dt (after the first fix).
    if (i > 0 && t >= dropout_until && rng.Uniform() < dropouts_per_s * dt)
      dropout_until = t + rng.Uniform(dropout_lo_s, dropout_hi_s);
    if (t < dropout_until) continue;
    out[i] = e;
  }
  return out;
}

}  // namespace mavloc::synth
