// mavloc-inspect TILE [--panoramas | --cutouts] [--no-checksum]
//
// Opens and verifies a tile database (.mavdb) and prints
//   (default)     a summary: counts, descriptor type, bytes per section,
//                 absolute E/N/U bounds, crs, origin, provenance, load time;
//   --panoramas   the refined panorama poses as groundtruth/panoramas.csv
//                 (pano_id,E,N,U,qw,qx,qy,qz; absolute), to stdout;
//   --cutouts     one CSV row per cutout: id, panorama, yaw/pitch/hfov, size,
//                 E,N,U, quaternion, feature count.
// Bad input: one message naming the file and the problem, exit code 1.
#include <algorithm>
#include <cinttypes>
#include <cstdio>
#include <cstring>
#include <limits>
#include <string>

#include "common/csv.h"
#include "common/error.h"
#include "common/tile_reader.h"

namespace {

using mavloc::FormatFixed;

void Usage() {
  std::fprintf(stderr,
               "usage: mavloc-inspect TILE [--panoramas | --cutouts] [--no-checksum]\n"
               "  (default)     summary of the tile database\n"
               "  --panoramas   refined panorama poses, groundtruth/panoramas.csv format\n"
               "  --cutouts     cutout poses and feature counts, CSV\n"
               "  --no-checksum skip the payload checksum (structure is still verified)\n");
}

// Quaternion fields as the dataset writers format them (qw >= 0, 9 decimals).
std::string QuatText(const mavloc::Mat3& r) {
  mavloc::Quat q(r);
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1;
  return FormatFixed(q.w(), 9) + "," + FormatFixed(q.x(), 9) + "," + FormatFixed(q.y(), 9) + "," +
         FormatFixed(q.z(), 9);
}

std::string PositionText(const mavloc::Vec3& p) {
  return FormatFixed(p.x(), 4) + "," + FormatFixed(p.y(), 4) + "," + FormatFixed(p.z(), 4);
}

std::string Bytes(uint64_t n) {
  char buf[64];
  if (n >= (uint64_t{1} << 20))
    std::snprintf(buf, sizeof buf, "%" PRIu64 " (%.1f MiB)", n, static_cast<double>(n) / (1 << 20));
  else
    std::snprintf(buf, sizeof buf, "%" PRIu64, n);
  return buf;
}

void PrintPanoramas(const mavloc::TileReader& t) {
  std::printf("pano_id,E,N,U,qw,qx,qy,qz\n");
  for (size_t i = 0; i < t.num_panoramas(); ++i) {
    const mavloc::TilePanoramaView p = t.panorama(i);
    std::printf("%.*s,%s,%s\n", static_cast<int>(p.id.size()), p.id.data(),
                PositionText(p.world_from_pano.position).c_str(), QuatText(p.world_from_pano.world_from_cam).c_str());
  }
}

void PrintCutouts(const mavloc::TileReader& t) {
  std::printf("cutout_id,pano_id,yaw_deg,pitch_deg,hfov_deg,width,height,E,N,U,qw,qx,qy,qz,features\n");
  for (size_t i = 0; i < t.num_cutouts(); ++i) {
    const mavloc::TileCutoutView c = t.cutout(i);
    const std::string_view pano = t.panorama(c.panorama).id;
    std::printf("%.*s,%.*s,%s,%s,%s,%u,%u,%s,%s,%u\n", static_cast<int>(c.id.size()), c.id.data(),
                static_cast<int>(pano.size()), pano.data(), FormatFixed(c.yaw_deg, 3).c_str(),
                FormatFixed(c.pitch_deg, 3).c_str(), FormatFixed(c.hfov_deg, 3).c_str(), c.width, c.height,
                PositionText(c.world_from_cam.position).c_str(), QuatText(c.world_from_cam.world_from_cam).c_str(),
                c.feature_count);
  }
}

void PrintSummary(const mavloc::TileReader& t) {
  const mavloc::TileHeader& h = t.header();
  std::printf("tile            %s\n", t.path().c_str());
  std::printf("file bytes      %s\n", Bytes(t.file_bytes()).c_str());
  std::printf("format/schema   %u / %u\n", h.format_version, h.schema_version);
  std::printf("checksum        xxh64 %016" PRIx64 " %s\n", h.payload_checksum,
              t.checksum_verified() ? "ok" : "not verified (--no-checksum)");
  std::printf("load ms         %.2f (mmap + verification)\n", t.open_ms());
  std::printf("crs             %.*s\n", static_cast<int>(t.crs().size()), t.crs().data());
  std::printf("origin E,N,U    %s\n", PositionText(t.origin()).c_str());
  std::printf("panoramas       %zu (refined %zu)\n", t.num_panoramas(), [&] {
    size_t n = 0;
    for (size_t i = 0; i < t.num_panoramas(); ++i) n += t.panorama(i).refined ? 1 : 0;
    return n;
  }());
  std::printf("cutouts         %zu\n", t.num_cutouts());
  std::printf("features        %zu\n", t.num_features());
  std::printf("descriptors     %s, %u bytes each\n", mavloc::DescriptorTypeName(t.descriptor_type()),
              t.descriptor_bytes());

  // Bounds over panorama, cutout and feature positions, absolute.
  mavloc::Vec3 lo = mavloc::Vec3::Constant(std::numeric_limits<double>::infinity());
  mavloc::Vec3 hi = -lo;
  auto extend = [&](const mavloc::Vec3& p) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  };
  for (size_t i = 0; i < t.num_panoramas(); ++i) extend(t.panorama(i).world_from_pano.position);
  for (size_t i = 0; i < t.num_cutouts(); ++i) extend(t.origin() + t.cutout_position_rel(i));
  for (const mavloc::TilePoint3f& p : t.points3d()) extend(t.origin() + mavloc::Vec3(p.x, p.y, p.z));
  if (lo.allFinite()) {
    std::printf("bounds E        %s .. %s\n", FormatFixed(lo.x(), 3).c_str(), FormatFixed(hi.x(), 3).c_str());
    std::printf("bounds N        %s .. %s\n", FormatFixed(lo.y(), 3).c_str(), FormatFixed(hi.y(), 3).c_str());
    std::printf("bounds U        %s .. %s\n", FormatFixed(lo.z(), 3).c_str(), FormatFixed(hi.z(), 3).c_str());
  }
  std::printf("grid            %u x %u cells of %s m\n", t.grid_cols(), t.grid_rows(),
              FormatFixed(t.grid_cell_m(), 2).c_str());
  std::printf("global index    %zu levels, %zu words, %zu postings, %s\n", t.vocabulary_level_sizes().size(),
              t.num_words(), t.postings().size(), mavloc::DescriptorTypeName(t.vocabulary_descriptor_type()));

  std::printf("section bytes\n");
  std::printf("  keypoints     %s\n", Bytes(t.keypoints().size_bytes()).c_str());
  std::printf("  descriptors   %s\n", Bytes(t.descriptors().size_bytes()).c_str());
  std::printf("  points3d      %s\n", Bytes(t.points3d().size_bytes()).c_str());
  std::printf("  quality       %s\n", Bytes(t.feature_quality().size_bytes()).c_str());
  std::printf("  centroids     %s\n", Bytes(t.vocabulary_centroids().size_bytes()).c_str());
  std::printf("  postings      %s\n", Bytes(t.postings().size_bytes()).c_str());
  const uint64_t bulk = t.keypoints().size_bytes() + t.descriptors().size_bytes() + t.points3d().size_bytes() +
                        t.feature_quality().size_bytes() + t.vocabulary_centroids().size_bytes() +
                        t.postings().size_bytes();
  std::printf("  other         %s\n", Bytes(h.payload_size - std::min<uint64_t>(bulk, h.payload_size)).c_str());

  const mavloc::TileProvenanceView pv = t.provenance();
  auto line = [](const char* key, std::string_view v) {
    std::printf("  %-14s%.*s\n", key, static_cast<int>(v.size()), v.data());
  };
  std::printf("provenance\n");
  line("builder", pv.builder_version);
  line("git", pv.git_describe);
  line("dataset", pv.dataset_name);
  line("dataset path", pv.dataset_path);
  line("created utc", pv.created_utc.empty() ? std::string_view("(not recorded)") : pv.created_utc);
  line("options", pv.options_text);
  for (size_t i = 0; i < pv.num_stage_timings; ++i) {
    const mavloc::TileStageTiming s = t.stage_timing(i);
    std::printf("  stage %-8.*s %s s\n", static_cast<int>(s.name.size()), s.name.data(), FormatFixed(s.seconds, 3).c_str());
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::string path;
  enum class Mode { kSummary, kPanoramas, kCutouts } mode = Mode::kSummary;
  mavloc::TileOpenOptions options;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--panoramas") {
      mode = Mode::kPanoramas;
    } else if (a == "--cutouts") {
      mode = Mode::kCutouts;
    } else if (a == "--no-checksum") {
      options.verify_checksum = false;
    } else if (a == "-h" || a == "--help") {
      Usage();
      return 0;
    } else if (!a.empty() && a[0] == '-') {
      std::fprintf(stderr, "mavloc-inspect: unknown option '%s'\n", a.c_str());
      Usage();
      return 2;
    } else if (path.empty()) {
      path = a;
    } else {
      std::fprintf(stderr, "mavloc-inspect: more than one TILE given\n");
      return 2;
    }
  }
  if (path.empty()) {
    Usage();
    return 2;
  }
  try {
    const std::unique_ptr<mavloc::TileReader> tile = mavloc::TileReader::Open(path, options);
    switch (mode) {
      case Mode::kSummary: PrintSummary(*tile); break;
      case Mode::kPanoramas: PrintPanoramas(*tile); break;
      case Mode::kCutouts: PrintCutouts(*tile); break;
    }
  } catch (const mavloc::InputError& e) {
    std::fprintf(stderr, "mavloc-inspect: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mavloc-inspect: %s: %s\n", path.c_str(), e.what());
    return 1;
  }
  return std::fflush(stdout) == 0 ? 0 : 1;
}
