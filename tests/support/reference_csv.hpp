// Reads the reference closed loops (tests/data/reference) and our trajectory.csv files.
#pragma once

#include <Eigen/Core>

#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace nmpc::test {

/// A CSV file as columns of strings, by header name.
struct CsvTable {
  std::vector<std::string> header;
  std::map<std::string, std::vector<std::string>> columns;
  size_t rows = 0;

  /// The column as numbers; empty cells (the reference's last row has no input) are skipped.
  std::vector<double> numbers(const std::string& name) const {
    auto it = columns.find(name);
    if (it == columns.end()) throw std::runtime_error("no column " + name);
    std::vector<double> out;
    for (const auto& cell : it->second)
      if (!cell.empty()) out.push_back(std::stod(cell));
    return out;
  }
};

inline CsvTable read_csv(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error("cannot open " + path);
  CsvTable t;
  std::string line;
  std::getline(f, line);
  std::stringstream hs(line);
  for (std::string cell; std::getline(hs, cell, ',');) t.header.push_back(cell);
  while (std::getline(f, line)) {
    if (line.empty()) continue;
    std::stringstream ls(line);
    size_t i = 0;
    for (std::string cell; i < t.header.size(); ++i) {
      if (!std::getline(ls, cell, ',')) cell.clear();
      t.columns[t.header[i]].push_back(cell);
    }
    ++t.rows;
  }
  return t;
}

/// Largest |a - b| over the first `count` entries, divided by the largest |a| (the reference's scale).
inline double scaled_max_difference(const std::vector<double>& a, const std::vector<double>& b, size_t count) {
  double scale = 0.0, diff = 0.0;
  for (size_t i = 0; i < a.size(); ++i) scale = std::max(scale, std::abs(a[i]));
  for (size_t i = 0; i < count; ++i) diff = std::max(diff, std::abs(a[i] - b[i]));
  return diff / scale;
}

}  // namespace nmpc::test
