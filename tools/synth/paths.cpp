#include "tools/synth/paths.h"

#include <algorithm>
#include <cmath>

namespace mavloc::synth {

SmoothPath::SmoothPath(const std::vector<Vec2>& w, double fillet_m) {
  if (w.size() < 2) return;
  std::vector<Vec2> coarse;
  coarse.push_back(w[0]);
  for (size_t i = 1; i + 1 < w.size(); ++i) {
    const Vec2 in = (w[i] - w[i - 1]), out = (w[i + 1] - w[i]);
    const double r = std::min({fillet_m, in.norm() / 2, out.norm() / 2});
    const Vec2 a = w[i] - in.normalized() * r, b = w[i] + out.normalized() * r;
    coarse.push_back(a);
    for (int k = 1; k < 16; ++k) {
      const double t = k / 16.0;
      coarse.push_back((1 - t) * (1 - t) * a + 2 * (1 - t) * t * w[i] + t * t * b);
    }
    coarse.push_back(b);
  }
  coarse.push_back(w.back());
  // Densify to <= 0.25 m steps.
  p_.push_back(coarse[0]);
  for (size_t i = 1; i < coarse.size(); ++i) {
    const Vec2 d = coarse[i] - coarse[i - 1];
    const int n = std::max(1, static_cast<int>(std::ceil(d.norm() / 0.25)));
    for (int k = 1; k <= n; ++k) p_.push_back(coarse[i - 1] + d * (static_cast<double>(k) / n));
  }
  s_.resize(p_.size());
  s_[0] = 0;
  for (size_t i = 1; i < p_.size(); ++i) s_[i] = s_[i - 1] + (p_[i] - p_[i - 1]).norm();
}

Vec2 SmoothPath::Position(double s) const {
  if (p_.empty()) return Vec2::Zero();
  s = std::clamp(s, 0.0, Length());
  const size_t i = std::upper_bound(s_.begin(), s_.end(), s) - s_.begin();
  if (i >= p_.size()) return p_.back();
  if (i == 0) return p_[0];
  const double seg = s_[i] - s_[i - 1];
  const double t = seg > 0 ? (s - s_[i - 1]) / seg : 0;
  return p_[i - 1] + t * (p_[i] - p_[i - 1]);
}

Vec2 SmoothPath::Tangent(double s) const {
  const double h = 0.6;
  const double s0 = std::clamp(s - h, 0.0, Length()), s1 = std::clamp(s + h, 0.0, Length());
  const Vec2 d = Position(s1) - Position(s0);
  return d.norm() > 0 ? Vec2(d.normalized()) : Vec2(1, 0);
}

std::vector<Vec2> SerpentineRoute(const City& city, int max_rows) {
  const int na = city.NumColumnStreets() - 1, nb = city.NumRowStreets() - 1;
  std::vector<Vec2> route;
  const int rows = std::max(1, std::min(max_rows, nb - 1));
  if (nb < 2) {
    route.push_back(city.NodeLocal(0, 0));
    route.push_back(city.NodeLocal(na, 0));
    return route;
  }
  for (int r = 0; r < rows; ++r) {
    const int j = 1 + r;
    const bool east = r % 2 == 0;
    route.push_back(city.NodeLocal(east ? 0 : na, j));
    route.push_back(city.NodeLocal(east ? na : 0, j));
  }
  return route;
}

double BearingDeg(const Vec2& d) { return RadToDeg(std::atan2(d.x(), d.y())); }

}  // namespace mavloc::synth
