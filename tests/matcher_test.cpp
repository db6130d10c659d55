// Tests of the descriptor matcher (runtime/matcher): agreement with a
// brute-force reference, the SIMD kernels against the portable one, the
// other-place ratio test, deadlines and bad input, and no heap allocation
// per call (of the matcher and the verifier).
#include <algorithm>
#include <bitset>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "runtime/matcher.h"
#include "runtime/verification.h"
#include "tests/support/alloc_counter.h"
#include "tests/test_util.h"


namespace mavloc {
namespace {

constexpr uint64_t kSeed = 20261213;

std::vector<uint8_t> RandomDescriptors(int count, int stride, std::mt19937_64* rng) {
  std::vector<uint8_t> d(static_cast<size_t>(count) * stride, 0);
  for (auto& b : d) b = static_cast<uint8_t>((*rng)());
  return d;
}

TEST(Matcher, AgreesWithBruteForceReference) {
  const uint64_t seed = testing::TestSeed(kSeed);
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  for (int bytes : {32, 48, 64}) {
    const int nq = 300, ndb = 2000, stride = 64;
    std::vector<uint8_t> db = RandomDescriptors(ndb, stride, &rng);
    std::vector<uint8_t> q = RandomDescriptors(nq, stride, &rng);
    std::vector<float> xy(2 * ndb);
    for (auto& v : xy) v = static_cast<float>(rng() % 640);
    // Half of the queries are noisy copies of database rows.
    for (int i = 0; i < nq; i += 2) {
      const int j = static_cast<int>(rng() % ndb);
      for (int k = 0; k < bytes; ++k) q[static_cast<size_t>(i) * stride + k] = db[static_cast<size_t>(j) * stride + k];
      for (int flip = 0; flip < 10; ++flip) {
        const int bit = static_cast<int>(rng() % (8 * bytes));
        q[static_cast<size_t>(i) * stride + bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
      }
    }
    MatcherOptions mo;
    mo.descriptor_bytes = bytes;
    mo.max_distance_bits = 8 * bytes;
    mo.max_query = nq;
    mo.max_db_per_cutout = ndb;
    Matcher matcher(mo);
    DescriptorSpan span{db.data(), ndb, stride, xy.data()};
    std::vector<DescriptorMatch> out(nq);
    const MatchReport rep = matcher.Match(q.data(), nq, stride, &span, 1, out.data(), nq);
    ASSERT_EQ(rep.status, MatchStatus::kOk);

    // Reference: plain loops with std::bitset popcounts.
    auto dist = [&](const uint8_t* a, const uint8_t* b) {
      int d = 0;
      for (int k = 0; k < bytes; ++k) d += static_cast<int>(std::bitset<8>(a[k] ^ b[k]).count());
      return d;
    };
    std::vector<int> ref_best(nq, -1), ref_d1(nq, 1 << 30), ref_d2(nq, 1 << 30);
    std::vector<int> db_best_q(ndb, -1), db_best_d(ndb, 1 << 30);
    for (int i = 0; i < nq; ++i)
      for (int j = 0; j < ndb; ++j) {
        const int d = dist(&q[static_cast<size_t>(i) * stride], &db[static_cast<size_t>(j) * stride]);
        if (d < ref_d1[i]) { ref_d2[i] = ref_d1[i]; ref_d1[i] = d; ref_best[i] = j; }
        else if (d < ref_d2[i]) ref_d2[i] = d;
        if (d < db_best_d[j]) { db_best_d[j] = d; db_best_q[j] = i; }
      }
    int expected = 0;
    for (int i = 0; i < nq; ++i) {
      // Random positions: the second best is at another place unless within 3 px (rare).
      if (db_best_q[ref_best[i]] == i && ref_d1[i] < mo.ratio * ref_d2[i]) ++expected;
    }
    int agree = 0;
    for (int k = 0; k < rep.matches; ++k) {
      const DescriptorMatch& m = out[static_cast<size_t>(k)];
      EXPECT_EQ(m.distance, ref_d1[m.query]);
      agree += m.db == ref_best[m.query] ? 1 : 0;
    }
    EXPECT_EQ(agree, rep.matches);
    EXPECT_NEAR(rep.matches, expected, 3) << "bytes " << bytes;
    EXPECT_GE(rep.matches, nq / 2 - 5);
    EXPECT_EQ(matcher.Distance(&q[0], &q[0]), 0);
  }
}

TEST(Matcher, SimdKernelsAgreeWithThePortableOne) {
  // The AVX-512, AVX2 and NEON kernels must return the portable kernel's matches
  // exactly (same candidates, same ties, same prefilter), for ORB's 32 compared
  // bytes, the odometry's 64 and 48 (the kernels' loop over any word count),
  // on random descriptors and noisy copies, query counts that do not fill a group of eight,
  // several cutouts, with and without the prefilter and the mutual check.
  const uint64_t seed = testing::TestSeed(kSeed);
  MAVLOC_SEED_TRACE(seed);
  std::mt19937_64 rng(seed);
  int kernels_run = 0;
  for (const MatcherKernel kernel : {MatcherKernel::kAvx512, MatcherKernel::kAvx2, MatcherKernel::kNeon}) {
  MatcherOptions probe;
  probe.kernel = kernel;
  if (Matcher(probe).kernel() != kernel) {
    std::printf("this CPU has no %s kernel: not compared\n", MatcherKernelName(kernel));
    continue;
  }
  ++kernels_run;
  for (int bytes : {32, 48, 64})
    for (int prefilter : {0, 24})
      for (bool mutual : {true, false}) {
        const int nq = 301, ndb = 700, cutouts = 3, stride = 64;
        std::vector<uint8_t> db = RandomDescriptors(ndb * cutouts, stride, &rng);
        std::vector<uint8_t> q = RandomDescriptors(nq, stride, &rng);
        std::vector<float> xy(2 * ndb * cutouts);
        for (auto& v : xy) v = static_cast<float>(rng() % 640);
        // Noisy copies (some with equal distances to two rows: ties) and
        // exact duplicates among the queries (ties in the mutual check).
        for (int i = 0; i < nq; ++i) {
          if (i % 3 == 2) continue;
          const int j = static_cast<int>(rng() % (ndb * cutouts));
          std::copy_n(&db[static_cast<size_t>(j) * stride], bytes, &q[static_cast<size_t>(i) * stride]);
          for (int flip = static_cast<int>(rng() % 30); flip > 0; --flip) {
            const int bit = static_cast<int>(rng() % (8 * bytes));
            q[static_cast<size_t>(i) * stride + bit / 8] ^= static_cast<uint8_t>(1u << (bit % 8));
          }
          if (i % 7 == 0 && i > 0) std::copy_n(&q[static_cast<size_t>(i - 1) * stride], stride, &q[static_cast<size_t>(i) * stride]);
        }
        std::vector<DescriptorSpan> spans;
        for (int c = 0; c < cutouts; ++c)
          spans.push_back({&db[static_cast<size_t>(c) * ndb * stride], ndb, stride, &xy[static_cast<size_t>(c) * ndb * 2]});
        MatcherOptions mo;
        mo.descriptor_bytes = bytes;
        mo.max_distance_bits = 8 * bytes;
        mo.prefilter_bits = prefilter;
        mo.mutual_check = mutual;
        mo.max_query = 320;
        mo.max_db_per_cutout = ndb;
        mo.kernel = kernel;
        Matcher simd(mo);
        mo.kernel = MatcherKernel::kPortable;
        Matcher portable(mo);
        ASSERT_EQ(simd.kernel(), kernel);
        ASSERT_EQ(portable.kernel(), MatcherKernel::kPortable);
        std::vector<DescriptorMatch> a(4096), b(4096);
        for (int count : {nq, 8, 5}) {
          const MatchReport ra = simd.Match(q.data(), count, stride, spans.data(), cutouts, a.data(), 4096);
          const MatchReport rb = portable.Match(q.data(), count, stride, spans.data(), cutouts, b.data(), 4096);
          SCOPED_TRACE(std::string(MatcherKernelName(kernel)) + " bytes " + std::to_string(bytes) + " prefilter " + std::to_string(prefilter) + " mutual " +
                       std::to_string(mutual) + " queries " + std::to_string(count));
          ASSERT_EQ(ra.status, MatchStatus::kOk);
          ASSERT_EQ(rb.status, MatchStatus::kOk);
          ASSERT_EQ(ra.matches, rb.matches);
          if (count == nq) {
            EXPECT_GT(ra.matches, nq / 3);
          }
          for (int k = 0; k < ra.matches; ++k) {
            EXPECT_EQ(a[k].query, b[k].query);
            EXPECT_EQ(a[k].cutout, b[k].cutout);
            EXPECT_EQ(a[k].db, b[k].db);
            EXPECT_EQ(a[k].distance, b[k].distance);
            EXPECT_EQ(a[k].second_distance, b[k].second_distance);
          }
        }
      }
  }
  if (kernels_run == 0) GTEST_SKIP() << "no SIMD kernel on this CPU: only the portable one runs";
}


TEST(Matcher, SamePlaceDuplicatesDoNotFailTheRatioTest) {
  // The same point stored twice (two simulated views) at one place: a plain
  // second-best ratio test would reject it, the other-place test keeps it.
  std::mt19937_64 rng(testing::TestSeed(kSeed));
  const int stride = 64;
  std::vector<uint8_t> db = RandomDescriptors(3, stride, &rng);
  std::vector<uint8_t> q(db.begin(), db.begin() + stride);
  for (int k = 0; k < stride; ++k) db[stride + k] = db[k];  // row 1: the same point from another view
  q[5] ^= 0x3;
  std::vector<float> xy = {100, 100, 101, 100, 400, 300};
  MatcherOptions mo;
  Matcher matcher(mo);
  DescriptorMatch out[4];
  DescriptorSpan span{db.data(), 3, stride, xy.data()};
  EXPECT_EQ(matcher.Match(q.data(), 1, stride, &span, 1, out, 4).matches, 1);
  span.xy = nullptr;  // without positions: the duplicate is the second best
  EXPECT_EQ(matcher.Match(q.data(), 1, stride, &span, 1, out, 4).matches, 0);
}

TEST(Matcher, DeadlineAndBadInput) {
  std::mt19937_64 rng(testing::TestSeed(kSeed));
  std::vector<uint8_t> db = RandomDescriptors(500, 64, &rng), q = RandomDescriptors(100, 64, &rng);
  MatcherOptions mo;
  mo.max_query = 100;
  mo.max_db_per_cutout = 500;
  Matcher matcher(mo);
  DescriptorSpan spans[2] = {{db.data(), 500, 64, nullptr}, {db.data(), 500, 64, nullptr}};
  std::vector<DescriptorMatch> out(200);
  MatchReport rep = matcher.Match(q.data(), 100, 64, spans, 2, out.data(), 200, SteadyClock::now() - std::chrono::seconds(1));
  EXPECT_EQ(rep.status, MatchStatus::kOverBudget);
  EXPECT_EQ(rep.cutouts_done, 0);
  EXPECT_EQ(rep.matches, 0);
  rep = matcher.Match(q.data(), 101, 64, spans, 2, out.data(), 200);
  EXPECT_EQ(rep.status, MatchStatus::kBadInput);
  DescriptorSpan bad{db.data(), 500, 20, nullptr};
  EXPECT_EQ(matcher.Match(q.data(), 100, 64, &bad, 1, out.data(), 200).status, MatchStatus::kBadInput);
  EXPECT_THROW(Matcher(MatcherOptions{.descriptor_bytes = 12}), std::invalid_argument);
}

// ---- no heap allocation in steady state ----------------------------------------

TEST(Matcher, NoHeapAllocationPerCall) {
  if (!alloc_counter::Available()) GTEST_SKIP() << "allocation counting is off (AddressSanitizer owns malloc)";
  std::mt19937_64 rng(testing::TestSeed(kSeed));
  const int nq = 1000, ndb = 4000, cutouts = 8;
  std::vector<uint8_t> q = RandomDescriptors(nq, 64, &rng), db = RandomDescriptors(ndb * cutouts, 64, &rng);
  std::vector<float> xy(2 * ndb * cutouts);
  for (auto& v : xy) v = static_cast<float>(rng() % 640);
  for (int i = 0; i < nq; i += 3)  // some real matches
    std::copy_n(&db[static_cast<size_t>(i * 7 % (ndb * cutouts)) * 64], 64, &q[static_cast<size_t>(i) * 64]);
  std::vector<DescriptorSpan> spans;
  for (int c = 0; c < cutouts; ++c)
    spans.push_back({&db[static_cast<size_t>(c) * ndb * 64], ndb, 64, &xy[static_cast<size_t>(c) * ndb * 2]});
  MatcherOptions mo;
  mo.max_query = nq;
  mo.max_db_per_cutout = ndb;
  Matcher matcher(mo);
  std::vector<DescriptorMatch> out(8192);
  VerificationOptions vo;
  vo.max_matches = 8192;
  Verifier verifier(vo);
  std::vector<PointMatch> pm(2000);
  std::uniform_real_distribution<float> u(0, 600);
  for (size_t i = 0; i < pm.size(); ++i) {
    const float x = u(rng), y = u(rng);
    pm[i] = i % 3 == 0 ? PointMatch{u(rng), u(rng), x, y} : PointMatch{0.9f * x + 10, 0.8f * y + 5, x, y};
  }
  std::vector<uint8_t> keep(pm.size());
  // Warm-up, then count.
  matcher.Match(q.data(), nq, 64, spans.data(), cutouts, out.data(), 8192);
  verifier.Verify(pm.data(), static_cast<int>(pm.size()), keep.data());
  alloc_counter::Start();
  const MatchReport rep = matcher.Match(q.data(), nq, 64, spans.data(), cutouts, out.data(), 8192);
  const VerifyReport vrep = verifier.Verify(pm.data(), static_cast<int>(pm.size()), keep.data());
  EXPECT_EQ(alloc_counter::Stop(), 0);
  EXPECT_EQ(rep.status, MatchStatus::kOk);
  EXPECT_GT(rep.matches, 100);
  EXPECT_EQ(vrep.status, VerifyStatus::kOk);
  EXPECT_GT(vrep.kept, 1000);
}

}  // namespace
}  // namespace mavloc
