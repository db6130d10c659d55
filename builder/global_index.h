// Global index for finding candidate cutouts without a position prior
// (issue 4, item 6): a vocabulary tree over the binary descriptors and an
// inverted file with tf-idf weights (Nister & Stewenius, "Scalable
// recognition with a vocabulary tree", CVPR 2006). Binary descriptors are
// clustered by k-majority: k-means under the Hamming distance whose
// centroid is the bitwise majority of its members (Grana et al., "A fast
// approach for integrating ORB descriptors in the bag of words model",
// SPIE 2013).
//
// The tree is complete: level l has branching^(l+1) nodes, the children of
// node j of level l are nodes [j*b, (j+1)*b) of level l+1 (schemas/tile.fbs,
// GlobalIndex). A cluster with fewer members than b gets copies of its
// centroid as extra children, which no descriptor ever prefers (ties go to
// the first child).
//
// Scoring, stored as the tile's `scoring` text: a cutout d is the vector of
// d_w = tf(w, d) * idf(w), tf = occurrences of word w in d / features of d,
// idf = ln(cutouts / cutouts containing w); the postings hold d_w and
// cutout_norms the L1 norm |d|. A query q (same weights, idf from the tile)
// scores s(q, d) = sum over shared words of min(q_w / |q|, d_w / |d|), the
// histogram intersection of the L1-normalised vectors (= 1 - ||q^ - d^||_1 / 2),
// 1 for identical histograms, 0 for disjoint ones.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "builder/tile_writer.h"

namespace mavloc {

struct GlobalIndexOptions {
  int branching = 10;                     // children per node
  int levels = 3;                         // words = branching^levels (upper bound; reduced for small data)
  int min_descriptors_per_word = 20;      // levels are reduced until the sample has this many per word
  int max_training_descriptors = 150000;  // uniform sample of the database
  int iterations = 8;                     // k-majority rounds per node
  uint64_t seed = 1;
  std::string Check() const;
};

// One cutout's descriptors, stride kDescriptorStrideBytes (64).
struct DescriptorBlock {
  const uint8_t* data = nullptr;
  size_t count = 0;
};

// Builds the vocabulary on a sample of all descriptors, then the inverted
// file over all of them. descriptor_bytes_used: bytes of each 64-byte
// descriptor that carry bits (32 for ORB). Deterministic for a given seed.
TileContentGlobalIndex BuildGlobalIndex(const std::vector<DescriptorBlock>& cutouts, fb::DescriptorType type,
                                        int descriptor_bytes_used, const GlobalIndexOptions& options);

// Word of a descriptor (64-byte stride), descending the tree.
uint32_t QuantizeDescriptor(const TileContentGlobalIndex& index, const uint8_t* descriptor);

// Scores of all cutouts for a query's descriptors (the scoring above);
// for tests and tools (the runtime reads the tile in place).
std::vector<double> ScoreCutouts(const TileContentGlobalIndex& index, size_t num_cutouts, const DescriptorBlock& query);

}  // namespace mavloc
