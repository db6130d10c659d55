// mavloc-bench: the benchmark program of issue 6 (BENCHMARKS.md says how to
// run it and what each table measures).
// Subcommands print a markdown table and write it to --out DIR/<name>.md;
// tools/bench.sh runs them all and assembles BENCHMARKS.md.
//
//   solvers  our robust PnP vs OpenCV solvePnPRansac (EPnP, P3P, SQPnP,
//            USAC MAGSAC++) and OpenGV on identical correspondences
//   runtime  per-stage latency, throughput, allocations, memory, tile load
//            time and (with --dataset) accuracy of mavloc-localize's pipeline
//   builder  builder time per panorama and per stage, tile size per cutout
//   compare  flights scored side by side (mavloc vs the seed pipeline vs
//            COLMAP) with the ratios and targets
//   mavlink  pose known -> ODOMETRY on the wire (UDP loopback) against a bare datagram
//
// Run pinned to the 2 cores: taskset -c 0,1 build-bench/bin/mavloc-bench ...
#include <cstdio>
#include <exception>
#include <string>

#include "common/error.h"
#include "tools/bench/bench_util.h"

namespace {

constexpr const char* kUsage =
    "usage: mavloc-bench <subcommand> [options] [--out DIR]\n"
    "  solvers [--trials N] [--seed S] [--confidence P] [--points 100,500,2000] [--outliers 0,20,50,80]\n"
    "  runtime --db TILE --flight DATASET/flights/ID [--dataset DATASET] [--profile FILE]\n"
    "          [--budget-ms MS] [--repeats N] [--load-repeats N]\n"
    "  builder --work WORKDIR [--db TILE]\n"
    "  compare --dataset DATASET --flight ID --method NAME=POSES.csv[@MS_PER_FRAME] ...\n"
    "          [--reference NAME] [--note NAME=TEXT] [--cpu NAME=MS_PER_FRAME] [--common-frames]\n"
    "  mavlink [--frames N] [--rate HZ]\n"
    "Every subcommand prints a markdown table and writes it to DIR/<subcommand>.md with --out DIR.\n"
    "Pin to the 2 cores: taskset -c 0,1 mavloc-bench ...\n";

}  // namespace

int main(int argc, char** argv) {
  using namespace mavloc::bench;
  if (argc < 2 || std::string(argv[1]) == "-h" || std::string(argv[1]) == "--help") {
    std::fputs(kUsage, argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string sub = argv[1];
  try {
    const Args args(argc, argv, 2);
    if (sub == "solvers") return RunSolvers(args);
    if (sub == "runtime") return RunRuntime(args);
    if (sub == "builder") return RunBuilder(args);
    if (sub == "compare") return RunCompare(args);
    if (sub == "mavlink") return RunMavlink(args);
    std::fprintf(stderr, "mavloc-bench: unknown subcommand '%s'\n%s", sub.c_str(), kUsage);
    return 2;
  } catch (const mavloc::InputError& e) {
    std::fprintf(stderr, "mavloc-bench %s: %s\n", sub.c_str(), e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mavloc-bench %s: %s\n", sub.c_str(), e.what());
    return 1;
  }
}
