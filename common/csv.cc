#include "common/csv.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace rpl {

int CsvTable::Column(const std::string& name) const {
  for (size_t i = 0; i < header.size(); ++i) {
    if (header[i] == name) return static_cast<int>(i);
  }
  return -1;
}

std::vector<std::string> SplitCsvLine(const std::string& line) {
  std::vector<std::string> cells;
  std::string cell;
  auto flush = [&]() {
    size_t b = cell.find_first_not_of(" \t\r");
    size_t e = cell.find_last_not_of(" \t\r");
    cells.push_back(b == std::string::npos ? "" : cell.substr(b, e - b + 1));
    cell.clear();
  };
  for (char c : line) {
    if (c == ',') {
      flush();
    } else {
      cell.push_back(c);
    }
  }
  flush();
  return cells;
}

absl::StatusOr<CsvTable> ReadNumericCsv(const std::string& path,
                                        const std::vector<std::string>& required_columns,
                                        bool allow_extra_columns) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open file"));
  CsvTable table;
  table.path = path;
  std::string line;
  if (!std::getline(in, line)) {
    return absl::InvalidArgumentError(absl::StrCat(path, ":1: file is empty, expected header '",
                                                   absl::StrJoin(required_columns, ","), "'"));
  }
  table.header = SplitCsvLine(line);
  bool header_ok = table.header.size() >= required_columns.size() &&
                   (allow_extra_columns || table.header.size() == required_columns.size());
  for (size_t i = 0; header_ok && i < required_columns.size(); ++i) {
    header_ok = table.header[i] == required_columns[i];
  }
  if (!header_ok) {
    return absl::InvalidArgumentError(absl::StrCat(path, ":1: header is '", line, "', expected '",
                                                   absl::StrJoin(required_columns, ","), "'"));
  }
  int line_no = 1;
  int blank_line = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) {
      if (blank_line == 0) blank_line = line_no;
      continue;
    }
    if (blank_line != 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ":", blank_line, ": empty line before more data"));
    }
    std::vector<std::string> cells = SplitCsvLine(line);
    if (cells.size() != table.header.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ":", line_no, ": expected ", table.header.size(), " columns, got ", cells.size()));
    }
    std::vector<double> row(cells.size());
    for (size_t j = 0; j < cells.size(); ++j) {
      const char* begin = cells[j].c_str();
      char* end = nullptr;
      errno = 0;
      double v = std::strtod(begin, &end);
      if (cells[j].empty() || end != begin + cells[j].size() || errno == ERANGE ||
          !std::isfinite(v)) {
        return absl::InvalidArgumentError(absl::StrCat(path, ":", line_no, ": column '",
                                                       table.header[j], "' value '", cells[j],
                                                       "' is not a finite number"));
      }
      row[j] = v;
    }
    table.rows.push_back(std::move(row));
  }
  if (table.rows.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": no data rows after the header"));
  }
  return table;
}

}  // namespace rpl
