// A strict reader for the project's numeric CSV files: one header line, comma separated,
// '.' decimal point. Every error names the file and the 1-based line.
#ifndef RPL_COMMON_CSV_H_
#define RPL_COMMON_CSV_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace rpl {

struct CsvTable {
  std::string path;
  std::vector<std::string> header;
  // rows[i][j]: value of column j on data row i (file line i + 2).
  std::vector<std::vector<double>> rows;

  // Index of `name` in header, or -1.
  int Column(const std::string& name) const;
};

// Reads `path`. The header must start with `required_columns` (in that order); further
// columns are allowed only if `allow_extra_columns`. Every data cell must parse as a finite
// number. Empty lines at the end are ignored; an empty line in the middle is an error.
// Returns NotFound if the file cannot be opened, InvalidArgument naming "path:line" otherwise.
absl::StatusOr<CsvTable> ReadNumericCsv(const std::string& path,
                                        const std::vector<std::string>& required_columns,
                                        bool allow_extra_columns = false);

// Splits one CSV line on commas (no quoting: the project's files have none) and trims spaces
// and a trailing '\r'.
std::vector<std::string> SplitCsvLine(const std::string& line);

}  // namespace rpl

#endif  // RPL_COMMON_CSV_H_
