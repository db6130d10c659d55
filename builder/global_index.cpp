#include "builder/global_index.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <map>
#include <stdexcept>

#include "common/random.h"
#include "common/features/features.h"

namespace mavloc {

namespace {

constexpr size_t kStride = kDescriptorStrideBytes;

int Hamming(const uint8_t* a, const uint8_t* b, int words) {
  int d = 0;
  for (int i = 0; i < words; ++i) {
    uint64_t x, y;
    std::memcpy(&x, a + 8 * i, 8);
    std::memcpy(&y, b + 8 * i, 8);
    d += std::popcount(x ^ y);
  }
  return d;
}

// Index of the nearest of count centroids (ties: the first).
int Nearest(const uint8_t* centroids, int count, const uint8_t* d, int words) {
  int best = 0, best_dist = 1 << 30;
  for (int c = 0; c < count; ++c) {
    const int dist = Hamming(centroids + static_cast<size_t>(c) * kStride, d, words);
    if (dist < best_dist) {
      best_dist = dist;
      best = c;
    }
  }
  return best;
}

struct Trainer {
  const std::vector<const uint8_t*>& sample;
  int b, words, iterations;
  uint64_t rng;
  // levels[l]: node centroids of level l, kStride bytes each.
  std::vector<std::vector<uint8_t>> levels;

  // Clusters members into b centroids written to out (b * kStride), and the
  // member lists of each child.
  void Cluster(const std::vector<int>& members, uint8_t* out, std::vector<std::vector<int>>* children) {
    children->assign(static_cast<size_t>(b), {});
    const int n = static_cast<int>(members.size());
    // Seeding: k-means++ (Arthur & Vassilvitskii 2007) on the Hamming distance.
    std::vector<int> dist(static_cast<size_t>(n), 1 << 30);
    int seeded = 0;
    if (n > 0) {
      std::memcpy(out, sample[static_cast<size_t>(members[RandomIndex(rng, static_cast<uint32_t>(n))])], kStride);
      seeded = 1;
    }
    while (seeded < b && seeded < n) {
      double total = 0;
      const uint8_t* last = out + static_cast<size_t>(seeded - 1) * kStride;
      for (int i = 0; i < n; ++i) {
        dist[static_cast<size_t>(i)] =
            std::min(dist[static_cast<size_t>(i)], Hamming(last, sample[static_cast<size_t>(members[static_cast<size_t>(i)])], words));
        total += static_cast<double>(dist[static_cast<size_t>(i)]) * dist[static_cast<size_t>(i)];
      }
      if (total <= 0) break;  // every member equals a centroid
      double pick = RandomUniform01(rng) * total;
      int chosen = n - 1;
      for (int i = 0; i < n; ++i) {
        pick -= static_cast<double>(dist[static_cast<size_t>(i)]) * dist[static_cast<size_t>(i)];
        if (pick < 0) {
          chosen = i;
          break;
        }
      }
      std::memcpy(out + static_cast<size_t>(seeded) * kStride, sample[static_cast<size_t>(members[static_cast<size_t>(chosen)])], kStride);
      ++seeded;
    }
    const int k = std::max(seeded, 1);
    std::vector<int> assign(static_cast<size_t>(n), 0);
    std::vector<int> votes(static_cast<size_t>(k) * kStride * 8);
    std::vector<int> sizes(static_cast<size_t>(k));
    for (int it = 0; it < iterations && n > 0; ++it) {
      bool changed = it == 0;
      for (int i = 0; i < n; ++i) {
        const int c = Nearest(out, k, sample[static_cast<size_t>(members[static_cast<size_t>(i)])], words);
        if (c != assign[static_cast<size_t>(i)]) changed = true;
        assign[static_cast<size_t>(i)] = c;
      }
      if (!changed) break;
      // Bitwise majority of each cluster; an empty cluster keeps its centroid.
      std::fill(votes.begin(), votes.end(), 0);
      std::fill(sizes.begin(), sizes.end(), 0);
      for (int i = 0; i < n; ++i) {
        const int c = assign[static_cast<size_t>(i)];
        ++sizes[static_cast<size_t>(c)];
        const uint8_t* d = sample[static_cast<size_t>(members[static_cast<size_t>(i)])];
        int* v = votes.data() + static_cast<size_t>(c) * kStride * 8;
        for (int byte = 0; byte < words * 8; ++byte)
          for (int bit = 0; bit < 8; ++bit) v[byte * 8 + bit] += (d[byte] >> bit) & 1;
      }
      for (int c = 0; c < k; ++c) {
        if (sizes[static_cast<size_t>(c)] == 0) continue;
        uint8_t* cen = out + static_cast<size_t>(c) * kStride;
        const int* v = votes.data() + static_cast<size_t>(c) * kStride * 8;
        for (int byte = 0; byte < words * 8; ++byte) {
          uint8_t value = 0;
          for (int bit = 0; bit < 8; ++bit)
            if (2 * v[byte * 8 + bit] > sizes[static_cast<size_t>(c)]) value |= static_cast<uint8_t>(1u << bit);
          cen[byte] = value;
        }
      }
    }
    // Children beyond the distinct seeds: copies of the first, never preferred.
    for (int c = k; c < b; ++c) std::memcpy(out + static_cast<size_t>(c) * kStride, out, kStride);
    for (int i = 0; i < n; ++i)
      (*children)[static_cast<size_t>(assign[static_cast<size_t>(i)])].push_back(members[static_cast<size_t>(i)]);
  }
};

}  // namespace

std::string GlobalIndexOptions::Check() const {
  if (branching < 2 || branching > 64) return "branching must be in 2..64";
  if (levels < 1 || levels > 6) return "levels must be in 1..6";
  if (std::pow(branching, levels) > 4e6) return "branching^levels must stay below 4 million words";
  if (min_descriptors_per_word < 1) return "min_descriptors_per_word must be >= 1";
  if (max_training_descriptors < branching) return "max_training_descriptors must be >= branching";
  if (iterations < 1) return "iterations must be >= 1";
  return "";
}

TileContentGlobalIndex BuildGlobalIndex(const std::vector<DescriptorBlock>& cutouts, fb::DescriptorType type,
                                        int descriptor_bytes_used, const GlobalIndexOptions& options) {
  const std::string why = options.Check();
  if (!why.empty()) throw std::invalid_argument("GlobalIndexOptions: " + why);
  TileContentGlobalIndex index;
  size_t total = 0;
  for (const DescriptorBlock& c : cutouts) total += c.count;
  if (total == 0 || type == fb::DescriptorType::None) return index;  // no features: no index
  const int words = (descriptor_bytes_used + 7) / 8;

  // Uniform sample without replacement (partial Fisher-Yates over indices).
  uint64_t rng = options.seed;
  std::vector<const uint8_t*> all;
  all.reserve(total);
  for (const DescriptorBlock& c : cutouts)
    for (size_t i = 0; i < c.count; ++i) all.push_back(c.data + i * kStride);
  const size_t sample_n = std::min(all.size(), static_cast<size_t>(options.max_training_descriptors));
  for (size_t i = 0; i < sample_n; ++i) {
    const size_t j = i + RandomIndex(rng, static_cast<uint32_t>(all.size() - i));
    std::swap(all[i], all[j]);
  }
  std::vector<const uint8_t*> sample(all.begin(), all.begin() + static_cast<ptrdiff_t>(sample_n));

  int levels = options.levels;
  while (levels > 1 && static_cast<double>(sample_n) < options.min_descriptors_per_word * std::pow(options.branching, levels))
    --levels;
  const int b = options.branching;

  Trainer trainer{sample, b, words, options.iterations, rng, {}};
  std::vector<std::vector<int>> node_members(1);
  node_members[0].resize(sample_n);
  for (size_t i = 0; i < sample_n; ++i) node_members[0][i] = static_cast<int>(i);
  for (int l = 0; l < levels; ++l) {
    std::vector<uint8_t> level(node_members.size() * static_cast<size_t>(b) * kStride, 0);
    std::vector<std::vector<int>> next;
    next.reserve(node_members.size() * static_cast<size_t>(b));
    std::vector<std::vector<int>> children;
    for (size_t parent = 0; parent < node_members.size(); ++parent) {
      uint8_t* out = level.data() + parent * static_cast<size_t>(b) * kStride;
      if (node_members[parent].empty() && l > 0) {
        // A parent that no sample reached: its children copy it.
        const uint8_t* p = trainer.levels[static_cast<size_t>(l - 1)].data() + parent * kStride;
        for (int c = 0; c < b; ++c) std::memcpy(out + static_cast<size_t>(c) * kStride, p, kStride);
        children.assign(static_cast<size_t>(b), {});
      } else {
        trainer.Cluster(node_members[parent], out, &children);
      }
      for (auto& c : children) next.push_back(std::move(c));
    }
    trainer.levels.push_back(std::move(level));
    node_members = std::move(next);
  }

  index.descriptor_type = type;
  index.descriptor_bytes = static_cast<uint32_t>(kStride);
  size_t nodes = 1;
  for (int l = 0; l < levels; ++l) {
    nodes *= static_cast<size_t>(b);
    index.level_sizes.push_back(static_cast<uint32_t>(nodes));
    index.centroids.insert(index.centroids.end(), trainer.levels[static_cast<size_t>(l)].begin(),
                           trainer.levels[static_cast<size_t>(l)].end());
  }
  const size_t num_words = nodes;

  // Word counts per cutout -> tf-idf postings.
  std::vector<std::vector<std::pair<uint32_t, uint32_t>>> per_cutout(cutouts.size());  // (word, count)
  std::vector<uint32_t> cutouts_with_word(num_words, 0);
  for (size_t c = 0; c < cutouts.size(); ++c) {
    std::vector<uint32_t> ws(cutouts[c].count);
    for (size_t i = 0; i < cutouts[c].count; ++i) ws[i] = QuantizeDescriptor(index, cutouts[c].data + i * kStride);
    std::sort(ws.begin(), ws.end());
    for (size_t i = 0; i < ws.size();) {
      size_t j = i;
      while (j < ws.size() && ws[j] == ws[i]) ++j;
      per_cutout[c].emplace_back(ws[i], static_cast<uint32_t>(j - i));
      ++cutouts_with_word[ws[i]];
      i = j;
    }
  }
  index.word_idf.resize(num_words);
  for (size_t w = 0; w < num_words; ++w)
    index.word_idf[w] = cutouts_with_word[w] == 0
                            ? 0.0f
                            : static_cast<float>(std::log(static_cast<double>(cutouts.size()) / cutouts_with_word[w]));
  index.word_begin.assign(num_words + 1, 0);
  for (size_t w = 0; w < num_words; ++w) index.word_begin[w + 1] = index.word_begin[w] + cutouts_with_word[w];
  index.postings.resize(index.word_begin.back());
  index.cutout_norms.assign(cutouts.size(), 0.0f);
  std::vector<uint32_t> fill(index.word_begin.begin(), index.word_begin.end() - 1);
  for (size_t c = 0; c < cutouts.size(); ++c) {  // cutout order: postings of a word sorted by cutout
    double norm = 0;
    for (const auto& [w, count] : per_cutout[c]) {
      const float weight = static_cast<float>(count / static_cast<double>(cutouts[c].count) * index.word_idf[w]);
      index.postings[fill[w]++] = TilePosting{static_cast<uint32_t>(c), weight};
      norm += weight;
    }
    index.cutout_norms[c] = static_cast<float>(norm);
  }
  index.scoring =
      "tf-idf, L1 histogram intersection: d_w = (count of w in d / features of d) * idf_w, idf_w = ln(cutouts / "
      "cutouts with w), postings hold d_w, cutout_norms |d|_1; s(q, d) = sum_w min(q_w/|q|_1, d_w/|d|_1)";
  return index;
}

uint32_t QuantizeDescriptor(const TileContentGlobalIndex& index, const uint8_t* descriptor) {
  const int words = static_cast<int>(index.descriptor_bytes / 8);
  size_t node = 0, level_begin = 0, prev_size = 1;
  for (size_t l = 0; l < index.level_sizes.size(); ++l) {
    const size_t b = index.level_sizes[l] / prev_size;
    const size_t first = node * b;
    const int c = Nearest(index.centroids.data() + (level_begin + first) * kStride, static_cast<int>(b), descriptor, words);
    node = first + static_cast<size_t>(c);
    level_begin += index.level_sizes[l];
    prev_size = index.level_sizes[l];
  }
  return static_cast<uint32_t>(node);
}

std::vector<double> ScoreCutouts(const TileContentGlobalIndex& index, size_t num_cutouts, const DescriptorBlock& query) {
  std::vector<double> scores(num_cutouts, 0.0);
  if (index.level_sizes.empty() || query.count == 0) return scores;
  std::map<uint32_t, uint32_t> counts;
  for (size_t i = 0; i < query.count; ++i) ++counts[QuantizeDescriptor(index, query.data + i * kStride)];
  double qnorm = 0;
  std::vector<std::pair<uint32_t, double>> q;
  for (const auto& [w, n] : counts) {
    const double weight = n / static_cast<double>(query.count) * index.word_idf[w];
    q.emplace_back(w, weight);
    qnorm += weight;
  }
  if (qnorm <= 0) return scores;
  for (const auto& [w, weight] : q) {
    for (uint32_t p = index.word_begin[w]; p < index.word_begin[w + 1]; ++p) {
      const TilePosting& post = index.postings[p];
      const double dn = index.cutout_norms[post.cutout];
      if (dn > 0) scores[post.cutout] += std::min(weight / qnorm, post.weight / dn);
    }
  }
  return scores;
}

}  // namespace mavloc
