// A strict reader for the CSV tables of docs/dataset.md (header row, comma
// separated, '.' decimal point, no quoting). Every malformed input gets one
// InputError naming file, line, column and the problem.
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace mavloc {

class CsvTable {
 public:
  // Reads the whole file. Throws InputError if it cannot be read, is empty,
  // has duplicate header names, or a row with the wrong number of fields.
  static CsvTable Read(const std::string& path);
  static CsvTable Parse(const std::string& text, const std::string& name_for_errors);

  const std::string& path() const { return path_; }
  size_t rows() const { return cells_.size(); }

  // Index of a column; throws "missing column 'name'" if it is required and absent.
  int Column(const std::string& name) const;
  bool HasColumn(const std::string& name) const;
  // Column names in file order.
  const std::vector<std::string>& header() const { return header_; }

  // Raw text of a cell (row 0-based, data rows only).
  const std::string& Text(size_t row, int col) const { return cells_[row][col]; }
  bool Empty(size_t row, int col) const { return cells_[row][col].empty(); }
  // Parsed values; throw with file:line:column if the cell is not a finite
  // number (or integer), or is empty for the non-optional getters.
  double Double(size_t row, int col) const;
  long long Int(size_t row, int col) const;
  std::optional<double> OptionalDouble(size_t row, int col) const;
  std::optional<long long> OptionalInt(size_t row, int col) const;
  const std::string& NonEmpty(size_t row, int col) const;

  // 1-based file line of a data row, for messages.
  int LineOf(size_t row) const { return lines_[row]; }
  [[noreturn]] void Fail(size_t row, int col, const std::string& what) const;

 private:
  std::string path_;
  std::vector<std::string> header_;
  std::vector<std::vector<std::string>> cells_;
  std::vector<int> lines_;
};

// Writes a CSV file atomically (temp file + rename). Numbers are formatted by
// the caller; FormatDouble gives the shortest text that round-trips.
class CsvWriter {
 public:
  CsvWriter(const std::string& path, const std::vector<std::string>& header);
  ~CsvWriter();
  CsvWriter(const CsvWriter&) = delete;
  CsvWriter& operator=(const CsvWriter&) = delete;

  void Row(const std::vector<std::string>& fields);
  // Flushes and renames into place. Throws InputError on I/O failure.
  void Close();

 private:
  std::string path_, tmp_path_;
  size_t columns_;
  struct Impl;
  Impl* impl_;
};

// Fixed-point with `decimals` digits, or "" for nullopt.
std::string FormatFixed(double value, int decimals);
std::string FormatOptional(const std::optional<double>& value, int decimals);
// Shortest decimal text that parses back to exactly `value` (%.17g trimmed).
std::string FormatDouble(double value);

}  // namespace mavloc
