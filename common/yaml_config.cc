#include "common/yaml_config.h"

#include <fstream>
#include <functional>
#include <sstream>

#include "absl/strings/str_cat.h"

namespace rpl {
namespace {

std::string Join(const std::string& path, const std::string& key) {
  return path.empty() ? key : absl::StrCat(path, ".", key);
}

std::string Describe(const YAML::Node& node) {
  if (node.IsScalar()) return absl::StrCat("'", node.Scalar(), "'");
  if (node.IsSequence()) return "a list";
  if (node.IsMap()) return "a mapping";
  return "nothing";
}

// Reports the first key under `node` (at `path`) that was never consumed.
void FindUnknown(const YAML::Node& node, const std::string& path, const internal::YamlContext& ctx,
                 std::string* error) {
  if (!error->empty() || !node.IsMap()) return;
  for (const auto& kv : node) {
    std::string key = kv.first.Scalar();
    std::string full = Join(path, key);
    if (ctx.consumed.count(full) == 0) {
      *error = absl::StrCat(ctx.file, ":", kv.first.Mark().line + 1, ": unknown key '", full, "'");
      return;
    }
    FindUnknown(kv.second, full, ctx, error);
  }
}

}  // namespace

std::string YamlSection::PathOf(const char* key) const { return Join(path_, key); }

bool YamlSection::Take(const char* key, YAML::Node* node) {
  if (!node_.IsMap()) return false;
  ctx_->consumed.insert(Join(path_, key));
  const YAML::Node& map = node_;
  YAML::Node n = map[key];
  if (!n.IsDefined() || n.IsNull()) return false;
  *node = n;
  return true;
}

std::string YamlSection::Where(const char* key) const {
  if (node_.IsMap()) {
    const YAML::Node& map = node_;
    YAML::Node n = map[key];
    if (n.IsDefined() && !n.IsNull()) {
      return absl::StrCat(ctx_->file, ":", n.Mark().line + 1, ": ", PathOf(key));
    }
  }
  return absl::StrCat(ctx_->file, ": ", PathOf(key));
}

absl::Status YamlSection::AtField(const absl::Status& valid) const {
  if (valid.ok()) return valid;
  const std::string msg(valid.message());
  const std::string field = msg.substr(0, msg.find_first_of(": ("));
  if (field.empty()) return absl::Status(valid.code(), absl::StrCat(ctx_->file, ": ", msg));
  // Down the dotted path one section at a time. No YamlSection is assigned to: assigning a
  // YAML::Node writes through to the node it refers to (it would overwrite the document).
  std::function<std::string(const YamlSection&, size_t)> where = [&](const YamlSection& at,
                                                                     size_t begin) {
    const size_t dot = field.find('.', begin);
    if (dot == std::string::npos) return at.Where(field.substr(begin).c_str());
    YamlSection copy = at;
    return where(copy.Section(field.substr(begin, dot - begin).c_str()), dot + 1);
  };
  return absl::Status(valid.code(), absl::StrCat(where(*this, 0), msg.substr(field.size())));
}

void YamlSection::Fail(const YAML::Node& at, const std::string& field, const std::string& message) {
  if (!ctx_->first_error.empty()) return;
  ctx_->first_error = absl::StrCat(ctx_->file, ":", at.Mark().line + 1, ": ", field, ": ", message);
}

#define RPL_YAML_READ_SCALAR(TYPE, WHAT)                                          \
  void YamlSection::Read(const char* key, TYPE* out) {                            \
    YAML::Node n;                                                                 \
    if (!Take(key, &n)) return;                                                   \
    try {                                                                         \
      if (!n.IsScalar()) throw YAML::Exception(n.Mark(), "not a scalar");         \
      *out = n.as<TYPE>();                                                        \
    } catch (const YAML::Exception&) {                                            \
      Fail(n, PathOf(key), absl::StrCat("expected " WHAT ", got ", Describe(n))); \
    }                                                                             \
  }
RPL_YAML_READ_SCALAR(double, "a number")
RPL_YAML_READ_SCALAR(int, "an integer")
RPL_YAML_READ_SCALAR(uint64_t, "a non-negative integer")
RPL_YAML_READ_SCALAR(bool, "true or false")
RPL_YAML_READ_SCALAR(std::string, "a string")
#undef RPL_YAML_READ_SCALAR

void YamlSection::Read(const char* key, std::vector<double>* out) {
  YAML::Node n;
  if (!Take(key, &n)) return;
  if (!n.IsSequence()) {
    Fail(n, PathOf(key), absl::StrCat("expected a list of numbers, got ", Describe(n)));
    return;
  }
  std::vector<double> values;
  for (const auto& item : n) {
    try {
      if (!item.IsScalar()) throw YAML::Exception(item.Mark(), "not a scalar");
      values.push_back(item.as<double>());
    } catch (const YAML::Exception&) {
      Fail(item, PathOf(key), absl::StrCat("expected a number in the list, got ", Describe(item)));
      return;
    }
  }
  *out = std::move(values);
}

void YamlSection::Read(const char* key, std::vector<int64_t>* out) {
  YAML::Node n;
  if (!Take(key, &n)) return;
  if (!n.IsSequence()) {
    Fail(n, PathOf(key), absl::StrCat("expected a list of integers, got ", Describe(n)));
    return;
  }
  std::vector<int64_t> values;
  for (const auto& item : n) {
    try {
      if (!item.IsScalar()) throw YAML::Exception(item.Mark(), "not a scalar");
      values.push_back(item.as<int64_t>());
    } catch (const YAML::Exception&) {
      Fail(item, PathOf(key), absl::StrCat("expected an integer in the list, got ", Describe(item)));
      return;
    }
  }
  *out = std::move(values);
}

void YamlSection::Read(const char* key, std::vector<std::string>* out) {
  YAML::Node n;
  if (!Take(key, &n)) return;
  if (!n.IsSequence()) {
    Fail(n, PathOf(key), absl::StrCat("expected a list of strings, got ", Describe(n)));
    return;
  }
  std::vector<std::string> values;
  for (const auto& item : n) {
    if (!item.IsScalar()) {
      Fail(item, PathOf(key), absl::StrCat("expected a string in the list, got ", Describe(item)));
      return;
    }
    values.push_back(item.Scalar());
  }
  *out = std::move(values);
}

YamlSection YamlSection::Section(const char* key) {
  YAML::Node n;
  if (!Take(key, &n)) return YamlSection(YAML::Node(), PathOf(key), ctx_);
  if (!n.IsMap()) {
    Fail(n, PathOf(key), absl::StrCat("expected a mapping, got ", Describe(n)));
    return YamlSection(YAML::Node(), PathOf(key), ctx_);
  }
  return YamlSection(n, PathOf(key), ctx_);
}

YamlDocument::YamlDocument(YAML::Node root, std::string file)
    : root_(std::move(root)), ctx_(std::make_shared<internal::YamlContext>()) {
  ctx_->file = std::move(file);
}

absl::StatusOr<YamlDocument> YamlDocument::LoadString(const std::string& text,
                                                      const std::string& name) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, ":", e.mark.line + 1, ":", e.mark.column + 1, ": ", e.msg));
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": ", e.what()));
  }
  if (root.IsNull() || !root.IsDefined()) root = YAML::Node(YAML::NodeType::Map);
  if (!root.IsMap()) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, ":", root.Mark().line + 1, ": the top level must be a mapping"));
  }
  return YamlDocument(root, name);
}

absl::StatusOr<YamlDocument> YamlDocument::LoadFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open config file"));
  std::stringstream ss;
  ss << in.rdbuf();
  return LoadString(ss.str(), path);
}

absl::Status YamlDocument::Finish() const {
  if (!ctx_->first_error.empty()) return absl::InvalidArgumentError(ctx_->first_error);
  std::string unknown;
  FindUnknown(root_, "", *ctx_, &unknown);
  if (!unknown.empty()) return absl::InvalidArgumentError(unknown);
  return absl::OkStatus();
}

}  // namespace rpl
