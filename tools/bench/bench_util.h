// Shared pieces of mavloc-bench (tools/bench/): command-line arguments,
// statistics, markdown tables written both to stdout and to --out
// DIR/<name>.md, the process's heap-allocation counter (a global operator
// new in this binary only, like tests/runtime_test.cpp) and its resident
// memory (/proc/self/status).
//
// A benchmark program, not a test: it asserts nothing, it measures. Pinning
// to the 2 cores is the caller's job (`taskset -c 0,1`, tools/bench.sh).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace mavloc::bench {

// --key value pairs (a key may repeat) and bare flags (--key with no value
// before the next --option). Unknown keys are the subcommand's business.
class Args {
 public:
  Args(int argc, char** argv, int first);
  bool Has(const std::string& key) const { return values_.count(key) > 0; }
  // Last value of --key, or fallback. Throws InputError("arguments") when
  // required and missing.
  std::string Get(const std::string& key, const std::string& fallback = "") const;
  std::string Require(const std::string& key) const;
  double Number(const std::string& key, double fallback) const;
  std::vector<std::string> All(const std::string& key) const;

 private:
  std::map<std::string, std::vector<std::string>> values_;
};

// Markdown table.
struct Table {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::string Markdown() const;
};

// printf into a std::string.
std::string Fmt(const char* format, ...) __attribute__((format(printf, 1, 2)));

// q-quantile (0..1) by linear interpolation; 0 for an empty input.
double QuantileOf(std::vector<double> values, double q);

// Prints `text` and writes it to out_dir/<name>.md (out_dir may be empty:
// print only). Throws InputError if the file cannot be written.
void Publish(const std::string& out_dir, const std::string& name, const std::string& text);

// Counting of heap allocations (malloc and its kin, any thread) while
// enabled: tests/support/alloc_counter.h, the image codecs' apart.
void StartCountingAllocations();
long long StopCountingAllocations();  // returns the count since Start

// VmHWM and VmRSS of this process in MB (0 if /proc is not there).
struct ProcessMemory {
  double peak_resident_mb = 0;  // VmHWM
  double resident_mb = 0;       // VmRSS
};
ProcessMemory ReadProcessMemory();

// The subcommands (bench_solvers.cpp, bench_runtime.cpp, bench_builder.cpp,
// bench_compare.cpp). Each returns the process exit status.
int RunSolvers(const Args& args);
int RunRuntime(const Args& args);
int RunBuilder(const Args& args);
int RunCompare(const Args& args);
int RunMavlink(const Args& args);  // bench_mavlink.cpp

}  // namespace mavloc::bench
