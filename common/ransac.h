// LO-RANSAC as a template over a model estimator.
//
// Methods:
//  - RANSAC: M. Fischler, R. Bolles, CACM 1981; the number of iterations
//    from the inlier ratio w and the confidence p: log(1 - p) / log(1 - w^s).
//  - Scoring: MSAC (P. Torr, A. Zisserman, CVIU 2000), sum of
//    min(e^2, t^2), with early bail-out once a model cannot beat the best,
//    and Capel's statistical bail-out (BMVC 2005) on the inlier count so
//    far against the best model's inlier ratio (ransac_detail::Score).
//  - Local optimisation: O. Chum, J. Matas, J. Kittler, "Locally Optimized
//    RANSAC", DAGM 2003, in the iterated least-squares form of K. Lebeda,
//    J. Matas, O. Chum, "Fixing the Locally Optimized RANSAC", BMVC 2012: on
//    every new best model, refit on its inliers and repeat while it helps;
//    the final model likewise (final_polish_rounds).
//  - Optional progressive sampling, a simplified PROSAC (O. Chum, J. Matas,
//    CVPR 2005): with data sorted by decreasing match quality, samples are
//    drawn from the best n(t) points, n(t) growing linearly to all of them
//    over progressive_growth_iterations; it may also stop early once a
//    well-supported prefix makes a better model unlikely (PROSAC's
//    maximality criterion, simplified; see ProgressiveRequiredIterations).
//
// Estimator concept (no virtual calls, no std::function):
//   using Model = ...;
//   static constexpr int kSampleSize;      // minimal sample
//   static constexpr int kMaxModels;       // solutions per minimal sample
//   int NumData() const;
//   int SolveMinimal(const int* sample, Model* models);  // returns count
//   double SquaredError(const Model&, int i) const;      // residual^2 (inf if invalid)
//   bool Refine(const int* inliers, int num_inliers, Model* model);  // LO
//
// Anytime: the deadline (steady_clock) is checked every
// deadline_check_every iterations; on expiry the best model so far is
// returned with termination kDeadline. Deterministic for a given RNG state.
// No heap allocation: the caller provides an index buffer and the mask.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "common/random.h"

namespace mavloc {

using SteadyTime = std::chrono::steady_clock::time_point;

enum class RansacTermination {
  kConverged,        // the confidence-derived iteration count was reached
  kMaxIterations,    // stopped by max_iterations
  kDeadline,         // stopped by the deadline, best model so far returned
  kTooFewPoints,     // fewer correspondences than the estimator needs
  kDegenerate,       // no sample produced a supported model
  kInvalidInput,     // non-finite coordinates or bad options
  kCapacityExceeded  // more correspondences than the preallocated buffers
};

inline const char* ToString(RansacTermination t) {
  switch (t) {
    case RansacTermination::kConverged: return "converged";
    case RansacTermination::kMaxIterations: return "max_iterations";
    case RansacTermination::kDeadline: return "deadline";
    case RansacTermination::kTooFewPoints: return "too_few_points";
    case RansacTermination::kDegenerate: return "degenerate";
    case RansacTermination::kInvalidInput: return "invalid_input";
    case RansacTermination::kCapacityExceeded: return "capacity_exceeded";
  }
  return "unknown";
}

struct RansacOptions {
  double max_error = 2.0;  // inlier threshold, in the estimator's residual unit
  double confidence = 0.99;
  int min_iterations = 10;
  int max_iterations = 10000;
  int deadline_check_every = 8;  // iterations between clock reads
  bool local_optimization = true;
  int max_lo_steps = 3;  // refits per new best model
  // Refits of the final model on its own inliers, each kept while it
  // scores better (the inliers are selected again from the refitted
  // model). 1: one refit.
  int final_polish_rounds = 1;
  bool progressive_sampling = false;
  int progressive_growth_iterations = 200;

  bool Check(std::string* why) const {
    auto fail = [&](const char* m) {
      if (why) *why = m;
      return false;
    };
    if (!(max_error > 0)) return fail("max_error must be > 0");
    if (!(confidence > 0 && confidence < 1)) return fail("confidence must be in (0, 1)");
    if (min_iterations < 0 || max_iterations < 1 || min_iterations > max_iterations)
      return fail("need 0 <= min_iterations <= max_iterations, max_iterations >= 1");
    if (deadline_check_every < 1) return fail("deadline_check_every must be >= 1");
    if (max_lo_steps < 0) return fail("max_lo_steps must be >= 0");
    if (final_polish_rounds < 0) return fail("final_polish_rounds must be >= 0");
    if (progressive_growth_iterations < 1) return fail("progressive_growth_iterations must be >= 1");
    return true;
  }
};

template <class Model>
struct RansacReport {
  bool success = false;
  RansacTermination termination = RansacTermination::kDegenerate;
  int iterations = 0;
  int num_inliers = 0;
  double score = std::numeric_limits<double>::infinity();  // MSAC cost, lower is better
  Model model{};
};

// Number of iterations for confidence p when num_inliers of num_data are
// inliers and samples have sample_size points.
inline int RansacRequiredIterations(int num_inliers, int num_data, int sample_size, double confidence,
                                    int max_iterations) {
  if (num_data <= 0 || num_inliers <= 0) return max_iterations;
  const double w = static_cast<double>(num_inliers) / num_data;
  const double p_good = std::pow(w, sample_size);
  if (p_good >= 1.0) return 1;
  if (p_good <= 0.0) return max_iterations;
  const double n = std::log(1.0 - confidence) / std::log1p(-p_good);
  if (!(n < max_iterations)) return max_iterations;
  return std::max(1, static_cast<int>(std::ceil(n)));
}

namespace ransac_detail {

// MSAC score of a model with early bail-out; also counts inliers.
// Two bail-outs: the score exceeds the best's (exact: the model cannot
// win), and, after kBailOutMinPoints points, an inlier count so far more
// than kBailOutSigmas binomial sigmas below what the best model's inlier
// ratio predicts for that many points (D. Capel, "An effective bail-out
// test for RANSAC consensus scoring", BMVC 2005): with 80% outliers the
// score test fires only after most of the data, this one after a few
// dozen points. A model as good as the best fails it with probability
// about 0.13% per check (a better one less); best_inliers = 0 turns it
// off. PROSAC's quality order is not needed here (sampling uses it,
// scoring sums every point).
constexpr int kBailOutMinPoints = 32;
constexpr int kBailOutCheckEvery = 16;
constexpr double kBailOutSigmas = 3.0;

template <class Estimator>
double Score(const Estimator& est, const typename Estimator::Model& m, double t2, double bail,
             int* num_inliers, int best_inliers = 0) {
  const int n = est.NumData();
  const double w = n > 0 ? static_cast<double>(best_inliers) / n : 0.0;
  // The points in a fixed scrambled order (a prime stride, coprime to n):
  // the bail-out compares a prefix with the whole, and the data may be
  // grouped (matches pooled cutout by cutout).
  // Index i * stride mod n, stepped without a division per point.
  const int step = n > 0 ? static_cast<int>((n % 7919 != 0 ? 7919 : 7907) % n) : 0;
  double score = 0;
  int count = 0;
  int j = 0;
  for (int i = 0; i < n; ++i, j = j + step >= n ? j + step - n : j + step) {
    const double e2 = est.SquaredError(m, j);
    if (e2 < t2) {
      score += e2;
      ++count;
    } else {
      score += t2;
    }
    if (score > bail) break;
    const int seen = i + 1;
    if (best_inliers > 0 && seen >= kBailOutMinPoints && seen % kBailOutCheckEvery == 0 && seen < n) {
      const double expected = seen * w;
      if (count < expected - kBailOutSigmas * std::sqrt(expected * (1.0 - w))) {
        *num_inliers = count;
        return std::numeric_limits<double>::infinity();
      }
    }
  }
  *num_inliers = count;
  return score;
}

template <class Estimator>
int CollectInliers(const Estimator& est, const typename Estimator::Model& m, double t2, int* out) {
  const int n = est.NumData();
  int count = 0;
  for (int i = 0; i < n; ++i)
    if (est.SquaredError(m, i) < t2) out[count++] = i;
  return count;
}

// PROSAC's maximality stop (Chum, Matas 2005, sec. 2.2), simplified: with
// the data sorted by quality, the best model may be trusted once the
// iteration count for the inlier ratio I_m / m of some prefix m is reached,
// m chosen to minimise it. Guards against a lucky small prefix: m >= 20
// (or all data) and I_m >= sample size + 3.
template <class Estimator>
int ProgressiveRequiredIterations(const Estimator& est, const typename Estimator::Model& m, double t2,
                                  int sample_size, const RansacOptions& opt) {
  const int n = est.NumData();
  const int min_prefix = std::min(n, 20);
  int best = opt.max_iterations;
  int inliers = 0;
  for (int i = 0; i < n; ++i) {
    inliers += est.SquaredError(m, i) < t2 ? 1 : 0;
    const int prefix = i + 1;
    if (prefix < min_prefix || inliers < sample_size + 3) continue;
    int k = RansacRequiredIterations(inliers, prefix, sample_size, opt.confidence, opt.max_iterations);
    // Sampling reaches a prefix of this size only after the growth phase.
    const long reach = static_cast<long>(prefix - sample_size) * opt.progressive_growth_iterations /
                       std::max(1, n - sample_size);
    k = static_cast<int>(std::min<long>(opt.max_iterations, std::max<long>(k, reach)));
    best = std::min(best, k);
  }
  return best;
}

}  // namespace ransac_detail

// Runs LO-RANSAC. inlier_index_buffer and inlier_mask must hold
// est.NumData() entries; on return inlier_mask[i] = 1 for the inliers of the
// returned model (all 0 when no model). The options must pass Check().
template <class Estimator>
RansacReport<typename Estimator::Model> Ransac(Estimator& est, const RansacOptions& opt,
                                               SteadyTime deadline, uint64_t& rng,
                                               int* inlier_index_buffer, uint8_t* inlier_mask) {
  using Model = typename Estimator::Model;
  constexpr int s = Estimator::kSampleSize;
  RansacReport<Model> rep;
  const int n = est.NumData();
  std::fill(inlier_mask, inlier_mask + std::max(n, 0), uint8_t{0});
  if (n < s) {
    rep.termination = RansacTermination::kTooFewPoints;
    return rep;
  }
  const double t2 = opt.max_error * opt.max_error;
  Model models[Estimator::kMaxModels];
  int sample[s];
  int required = opt.max_iterations;
  bool have_model = false;
  rep.termination = RansacTermination::kMaxIterations;

  // Tries a candidate; keeps it if it beats the best, and returns whether it did.
  auto consider = [&](const Model& m) {
    int count = 0;
    const double score = ransac_detail::Score(est, m, t2, rep.score, &count, have_model ? rep.num_inliers : 0);
    if (score < rep.score) {
      rep.score = score;
      rep.num_inliers = count;
      rep.model = m;
      have_model = true;
      return true;
    }
    return false;
  };

  int it = 0;
  for (; it < opt.max_iterations; ++it) {
    if (it >= opt.min_iterations && it >= required) {
      rep.termination = RansacTermination::kConverged;
      break;
    }
    if (it % opt.deadline_check_every == 0 && it > 0 && std::chrono::steady_clock::now() >= deadline) {
      rep.termination = RansacTermination::kDeadline;
      break;
    }
    // Draw s distinct indices from the first `pool` data.
    int pool = n;
    if (opt.progressive_sampling) {
      const long grown = s + static_cast<long>(n - s) * it / opt.progressive_growth_iterations;
      pool = static_cast<int>(std::min<long>(n, std::max<long>(s, grown)));
    }
    for (int k = 0; k < s; ++k) {
      int idx;
      bool dup;
      do {
        idx = static_cast<int>(RandomIndex(rng, static_cast<uint32_t>(pool)));
        dup = false;
        for (int j = 0; j < k; ++j) dup |= sample[j] == idx;
      } while (dup);
      sample[k] = idx;
    }
    const int num_models = est.SolveMinimal(sample, models);
    for (int mi = 0; mi < num_models; ++mi) {
      if (!consider(models[mi])) continue;
      if (opt.local_optimization) {
        for (int lo = 0; lo < opt.max_lo_steps; ++lo) {
          const int count = ransac_detail::CollectInliers(est, rep.model, t2, inlier_index_buffer);
          if (count <= s) break;
          Model refined = rep.model;
          if (!est.Refine(inlier_index_buffer, count, &refined)) break;
          if (!consider(refined)) break;
        }
      }
      required = RansacRequiredIterations(rep.num_inliers, n, s, opt.confidence, opt.max_iterations);
      if (opt.progressive_sampling)
        required = std::min(required, ransac_detail::ProgressiveRequiredIterations(est, rep.model, t2, s, opt));
    }
  }
  rep.iterations = it;
  if (it == opt.max_iterations && rep.termination == RansacTermination::kMaxIterations && it >= required)
    rep.termination = RansacTermination::kConverged;

  if (!have_model || rep.num_inliers <= s) {
    if (rep.termination == RansacTermination::kConverged || rep.termination == RansacTermination::kMaxIterations)
      rep.termination = RansacTermination::kDegenerate;
    rep.success = false;
    rep.num_inliers = have_model ? rep.num_inliers : 0;
    if (!have_model) return rep;
  } else {
    rep.success = true;
  }
  // Final polish on all inliers, kept only if it scores better; the
  // inliers are selected again from the polished model and it is polished
  // again while that helps, up to final_polish_rounds (the minimal model's
  // inliers at the threshold's edge are not the refined model's).
  if (rep.success && opt.local_optimization) {
    for (int round = 0; round < opt.final_polish_rounds; ++round) {
      const int count = ransac_detail::CollectInliers(est, rep.model, t2, inlier_index_buffer);
      Model refined = rep.model;
      if (count <= s || !est.Refine(inlier_index_buffer, count, &refined) || !consider(refined)) break;
    }
  }
  for (int i = 0; i < n; ++i) inlier_mask[i] = est.SquaredError(rep.model, i) < t2 ? 1 : 0;
  int count = 0;
  for (int i = 0; i < n; ++i) count += inlier_mask[i];
  rep.num_inliers = count;
  return rep;
}

}  // namespace mavloc
