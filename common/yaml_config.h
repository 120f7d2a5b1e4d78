// Strict YAML configuration reading. Every key of the document must be read by the caller;
// a key nobody reads is reported as unknown. Errors name the file, the line and the dotted
// field ("config.yaml:7: vehicle.mass_kg: expected a number, got 'heavy'").
//
// Typical use:
//   ASSIGN_OR_RETURN(YamlDocument doc, YamlDocument::LoadFile(path));
//   YamlSection vehicle = doc.root().Section("vehicle");
//   vehicle.Read("mass_kg", &config.mass_kg);
//   RETURN_IF_ERROR(doc.Finish());   // first type error, or the first unknown key
//
// Not thread-safe; one document per loading thread.
#ifndef RPL_COMMON_YAML_CONFIG_H_
#define RPL_COMMON_YAML_CONFIG_H_

#include <cstdint>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "yaml-cpp/yaml.h"

namespace rpl {

namespace internal {
struct YamlContext {
  std::string file;
  std::string first_error;
  std::set<std::string> consumed;  // dotted paths read by the caller
};
}  // namespace internal

class YamlSection {
 public:
  // Each Read leaves *out unchanged when the key is absent. A present key of the wrong type
  // records an error (reported by YamlDocument::Finish).
  void Read(const char* key, double* out);
  void Read(const char* key, int* out);
  void Read(const char* key, uint64_t* out);
  void Read(const char* key, bool* out);
  void Read(const char* key, std::string* out);
  void Read(const char* key, std::vector<double>* out);
  // A list of integers; a fraction or a value outside int64 is an error, not a cast.
  void Read(const char* key, std::vector<int64_t>* out);
  void Read(const char* key, std::vector<std::string>* out);

  // A nested mapping; an absent key gives an empty section.
  YamlSection Section(const char* key);
  // The dotted path of `key` in this section, for error messages.
  std::string PathOf(const char* key) const;
  // "file:line: dotted.key" where `key` is present in this section, else "file: dotted.key":
  // the prefix of a caller's own validation message about the key's value.
  std::string Where(const char* key) const;
  // The project's validation idiom: a config's Validate() names the dotted field first
  // ("dds.domain_id: 231 is outside 0..230", "mpo.discount (2) ..."); called on the root
  // section, this points that message at the field's line ("file:line: dds.domain_id: ...").
  // OK stays OK; a message that names no field of the file gets the file's name.
  absl::Status AtField(const absl::Status& valid) const;

 private:
  friend class YamlDocument;
  YamlSection(YAML::Node node, std::string path, std::shared_ptr<internal::YamlContext> ctx)
      : node_(std::move(node)), path_(std::move(path)), ctx_(std::move(ctx)) {}
  // Marks `key` consumed and returns its node; false when absent or null.
  bool Take(const char* key, YAML::Node* node);
  void Fail(const YAML::Node& at, const std::string& field, const std::string& message);

  YAML::Node node_;
  std::string path_;
  std::shared_ptr<internal::YamlContext> ctx_;
};

class YamlDocument {
 public:
  // Parses `path`. NotFound if it cannot be opened; InvalidArgument ("file:line:col: ...") on a
  // syntax error or when the top level is not a mapping. An empty file is an empty mapping.
  static absl::StatusOr<YamlDocument> LoadFile(const std::string& path);
  // Parses YAML text; `name` stands for the file in messages.
  static absl::StatusOr<YamlDocument> LoadString(const std::string& text, const std::string& name);

  YamlSection root() { return YamlSection(root_, "", ctx_); }
  const std::string& file() const { return ctx_->file; }

  // OK, or InvalidArgument with the first type error or else the first unknown key.
  absl::Status Finish() const;

 private:
  YamlDocument(YAML::Node root, std::string file);
  YAML::Node root_;
  std::shared_ptr<internal::YamlContext> ctx_;
};

}  // namespace rpl

#endif  // RPL_COMMON_YAML_CONFIG_H_
