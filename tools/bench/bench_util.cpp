// See bench_util.h.
#include "tools/bench/bench_util.h"

#include <algorithm>
#include <atomic>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <new>
#include <sstream>

#include "common/error.h"

#include "tests/support/alloc_counter.h"

namespace mavloc::bench {

Args::Args(int argc, char** argv, int first) {
  for (int i = first; i < argc; ++i) {
    std::string key = argv[i];
    if (key.rfind("--", 0) != 0) throw InputError("arguments", "expected an --option, got '" + key + "'");
    key = key.substr(2);
    if (i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0) {
      values_[key].push_back(argv[++i]);
    } else {
      values_[key].push_back("");
    }
  }
}

std::string Args::Get(const std::string& key, const std::string& fallback) const {
  auto it = values_.find(key);
  return it == values_.end() ? fallback : it->second.back();
}

std::string Args::Require(const std::string& key) const {
  auto it = values_.find(key);
  if (it == values_.end() || it->second.back().empty()) throw InputError("arguments", "--" + key + " is required");
  return it->second.back();
}

double Args::Number(const std::string& key, double fallback) const {
  auto it = values_.find(key);
  if (it == values_.end()) return fallback;
  const std::string& text = it->second.back();
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0') throw InputError("arguments", "--" + key + " needs a number, not '" + text + "'");
  return v;
}

std::vector<std::string> Args::All(const std::string& key) const {
  auto it = values_.find(key);
  return it == values_.end() ? std::vector<std::string>{} : it->second;
}

std::string Table::Markdown() const {
  std::ostringstream s;
  auto line = [&](const std::vector<std::string>& cells) {
    s << "|";
    for (const std::string& c : cells) s << " " << c << " |";
    s << "\n";
  };
  line(header);
  s << "|";
  for (size_t i = 0; i < header.size(); ++i) s << (i == 0 ? "---|" : "---:|");
  s << "\n";
  for (const auto& r : rows) line(r);
  return s.str();
}

std::string Fmt(const char* format, ...) {
  char buffer[1024];
  va_list ap;
  va_start(ap, format);
  std::vsnprintf(buffer, sizeof buffer, format, ap);
  va_end(ap);
  return buffer;
}

double QuantileOf(std::vector<double> values, double q) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  const double pos = q * (values.size() - 1);
  const size_t lo = static_cast<size_t>(pos);
  const size_t hi = std::min(lo + 1, values.size() - 1);
  return values[lo] + (pos - lo) * (values[hi] - values[lo]);
}

void Publish(const std::string& out_dir, const std::string& name, const std::string& text) {
  std::fputs(text.c_str(), stdout);
  std::fflush(stdout);
  if (out_dir.empty()) return;
  std::filesystem::create_directories(out_dir);
  const std::string path = (std::filesystem::path(out_dir) / (name + ".md")).string();
  std::ofstream f(path);
  f << text;
  if (!f) throw InputError(path, "cannot write the table");
}

void StartCountingAllocations() { alloc_counter::Start(); }

long long StopCountingAllocations() { return alloc_counter::Stop(); }

ProcessMemory ReadProcessMemory() {
  ProcessMemory m;
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line)) {
    double kb = 0;
    if (std::sscanf(line.c_str(), "VmHWM: %lf kB", &kb) == 1) m.peak_resident_mb = kb / 1024.0;
    if (std::sscanf(line.c_str(), "VmRSS: %lf kB", &kb) == 1) m.resident_mb = kb / 1024.0;
  }
  return m;
}

}  // namespace mavloc::bench
