#include "common/csv.h"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <unordered_set>

#include "common/error.h"

namespace mavloc {
namespace {

std::vector<std::string> SplitFields(const std::string& line) {
  std::vector<std::string> out;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    std::string f = line.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    // Tolerate surrounding blanks (hand-edited files), never inside values.
    const size_t b = f.find_first_not_of(" \t");
    const size_t e = f.find_last_not_of(" \t");
    out.push_back(b == std::string::npos ? std::string() : f.substr(b, e - b + 1));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

}  // namespace

CsvTable CsvTable::Read(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "cannot open file");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError(path, "read error");
  return Parse(ss.str(), path);
}

CsvTable CsvTable::Parse(const std::string& text, const std::string& name) {
  CsvTable t;
  t.path_ = name;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  bool have_header = false;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line_no == 1 && line.size() >= 3 && line.compare(0, 3, "\xEF\xBB\xBF") == 0) line.erase(0, 3);
    if (line.find_first_not_of(" \t") == std::string::npos) continue;  // blank line
    if (line.find('"') != std::string::npos)
      throw InputError(name, line_no, static_cast<int>(line.find('"')) + 1,
                       "quotes are not allowed (docs/dataset.md: no quoting)");
    std::vector<std::string> fields = SplitFields(line);
    if (!have_header) {
      std::unordered_set<std::string> seen;
      for (size_t i = 0; i < fields.size(); ++i) {
        if (fields[i].empty()) throw InputError(name, line_no, static_cast<int>(i) + 1, "empty column name in header");
        if (!seen.insert(fields[i]).second)
          throw InputError(name, line_no, static_cast<int>(i) + 1, "duplicate column '" + fields[i] + "'");
      }
      t.header_ = std::move(fields);
      have_header = true;
      continue;
    }
    if (fields.size() != t.header_.size())
      throw InputError(name, line_no, 0,
                       "row has " + std::to_string(fields.size()) + " fields, header has " +
                           std::to_string(t.header_.size()));
    t.cells_.push_back(std::move(fields));
    t.lines_.push_back(line_no);
  }
  if (!have_header) throw InputError(name, "empty file: no header row");
  return t;
}

bool CsvTable::HasColumn(const std::string& n) const {
  for (const auto& h : header_)
    if (h == n) return true;
  return false;
}

int CsvTable::Column(const std::string& n) const {
  for (size_t i = 0; i < header_.size(); ++i)
    if (header_[i] == n) return static_cast<int>(i);
  throw InputError(path_, 1, 0, "missing column '" + n + "'");
}

void CsvTable::Fail(size_t row, int col, const std::string& what) const {
  throw InputError(path_, lines_[row], col + 1, "column '" + header_[col] + "': " + what);
}

const std::string& CsvTable::NonEmpty(size_t row, int col) const {
  if (cells_[row][col].empty()) Fail(row, col, "empty, a value is required");
  return cells_[row][col];
}

std::optional<double> CsvTable::OptionalDouble(size_t row, int col) const {
  const std::string& s = cells_[row][col];
  if (s.empty()) return std::nullopt;
  double v = 0;
  const char* end = s.data() + s.size();
  auto [ptr, ec] = std::from_chars(s.data(), end, v);
  if (ec != std::errc() || ptr != end) Fail(row, col, "'" + s + "' is not a number");
  if (!std::isfinite(v)) Fail(row, col, "'" + s + "' is not a finite number");
  return v;
}

std::optional<long long> CsvTable::OptionalInt(size_t row, int col) const {
  const std::string& s = cells_[row][col];
  if (s.empty()) return std::nullopt;
  long long v = 0;
  const char* end = s.data() + s.size();
  auto [ptr, ec] = std::from_chars(s.data(), end, v);
  if (ec != std::errc() || ptr != end) Fail(row, col, "'" + s + "' is not an integer");
  return v;
}

double CsvTable::Double(size_t row, int col) const {
  NonEmpty(row, col);
  return *OptionalDouble(row, col);
}

long long CsvTable::Int(size_t row, int col) const {
  NonEmpty(row, col);
  return *OptionalInt(row, col);
}

struct CsvWriter::Impl {
  std::ofstream out;
};

CsvWriter::CsvWriter(const std::string& path, const std::vector<std::string>& header)
    : path_(path), tmp_path_(path + ".tmp"), columns_(header.size()), impl_(new Impl) {
  impl_->out.open(tmp_path_, std::ios::binary | std::ios::trunc);
  if (!impl_->out) {
    delete impl_;
    throw InputError(path, "cannot create file");
  }
  Row(header);
}

CsvWriter::~CsvWriter() {
  if (impl_) {  // not closed: an exception unwound us; leave nothing half-written
    impl_->out.close();
    std::remove(tmp_path_.c_str());
    delete impl_;
  }
}

void CsvWriter::Row(const std::vector<std::string>& fields) {
  if (fields.size() != columns_)
    throw InputError(path_, "internal: row of " + std::to_string(fields.size()) + " fields for " +
                                std::to_string(columns_) + " columns");
  for (size_t i = 0; i < fields.size(); ++i) {
    if (i) impl_->out << ',';
    impl_->out << fields[i];
  }
  impl_->out << '\n';
}

void CsvWriter::Close() {
  impl_->out.close();
  const bool ok = !impl_->out.fail();
  delete impl_;
  impl_ = nullptr;
  if (!ok) {
    std::remove(tmp_path_.c_str());
    throw InputError(path_, "write failed");
  }
  if (std::rename(tmp_path_.c_str(), path_.c_str()) != 0) {
    std::remove(tmp_path_.c_str());
    throw InputError(path_, "cannot rename temporary file into place");
  }
}

std::string FormatFixed(double value, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, value);
  return buf;
}

std::string FormatOptional(const std::optional<double>& value, int decimals) {
  return value ? FormatFixed(*value, decimals) : std::string();
}

std::string FormatDouble(double value) {
  char buf[64];
  for (int prec = 6; prec <= 17; ++prec) {
    std::snprintf(buf, sizeof buf, "%.*g", prec, value);
    if (std::strtod(buf, nullptr) == value) break;
  }
  return buf;
}

}  // namespace mavloc
