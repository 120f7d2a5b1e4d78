#include "cli/fleet_config.h"

#include <map>
#include <set>

#include "absl/strings/str_cat.h"

namespace rpl::cli {

namespace {

std::string Where(const std::string& file, const YAML::Node& node, const std::string& key) {
  return node.Mark().line >= 0 ? absl::StrCat(file, ":", node.Mark().line + 1, ": ", key)
                               : absl::StrCat(file, ": ", key);
}

}  // namespace

absl::StatusOr<FleetConfig> LoadFleetConfig(const std::string& path) {
  FleetConfig c;
  if (path.empty()) return c;
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", e.what()));
  }
  if (root.IsNull()) return c;
  if (!root.IsMap()) return absl::InvalidArgumentError(absl::StrCat(path, ": not a mapping"));
  // Keys of each section that the fleet sets itself.
  const std::map<std::string, std::set<std::string>> reserved = {
      {"replay", {"listen_address", "metrics_address", "agent", "observation", "tls"}},
      {"learner",
       {"replay_address", "listen_address", "metrics_address", "out_dir", "agent", "tls", "fleet"}},
      {"actor", {"actor_id", "vehicles", "policy_address", "metrics_address", "agent", "tls"}},
  };
  try {
    for (const auto& kv : root) {
      const std::string key = kv.first.as<std::string>();
      const YAML::Node& v = kv.second;
      if (key == "out_dir") {
        c.out_dir = v.as<std::string>();
      } else if (key == "agent") {
        c.agent = v.as<std::string>();
        if (c.agent != "rpl" && c.agent != "rl") {
          return absl::InvalidArgumentError(
              absl::StrCat(Where(path, v, key), ": '", c.agent, "' is neither rpl nor rl"));
        }
      } else if (key == "observation") {
        c.observation = v.as<std::string>();
        if (c.observation != "eco_assist" && c.observation != "paper") {
          return absl::InvalidArgumentError(absl::StrCat(Where(path, v, key), ": '", c.observation,
                                                         "' is neither eco_assist nor paper"));
        }
      } else if (key == "dds") {
        for (const auto& d : v) {
          const std::string k = d.first.as<std::string>();
          if (k != "domain_id") {
            return absl::InvalidArgumentError(
                absl::StrCat(Where(path, d.first, "dds." + k), ": unknown key"));
          }
          c.domain_id = d.second.as<int>();
          if (c.domain_id < 0 || c.domain_id > 230) {
            return absl::InvalidArgumentError(absl::StrCat(
                Where(path, d.second, "dds.domain_id"), ": ", c.domain_id, " is outside 0..230"));
          }
        }
      } else if (key == "prometheus") {
        for (const auto& p : v) {
          const std::string k = p.first.as<std::string>();
          if (k == "enabled") {
            c.prometheus = p.second.as<bool>();
          } else if (k == "listen_address") {
            c.prometheus_address = p.second.as<std::string>();
          } else {
            return absl::InvalidArgumentError(
                absl::StrCat(Where(path, p.first, "prometheus." + k), ": unknown key"));
          }
        }
      } else if (reserved.count(key)) {
        if (!v.IsMap() && !v.IsNull()) {
          return absl::InvalidArgumentError(
              absl::StrCat(Where(path, v, key), ": expected a mapping"));
        }
        if (v.IsMap()) {
          for (const auto& s : v) {
            const std::string k = s.first.as<std::string>();
            if (reserved.at(key).count(k)) {
              return absl::InvalidArgumentError(absl::StrCat(Where(path, s.first, key + "." + k),
                                                             ": is set by the fleet; remove it"));
            }
            // The learner's and the actors' sim section: its observation is the fleet's.
            if (k == "sim" && key != "replay") {
              if (!s.second.IsMap() && !s.second.IsNull()) {
                return absl::InvalidArgumentError(
                    absl::StrCat(Where(path, s.second, key + ".sim"), ": expected a mapping"));
              }
              for (const auto& f : s.second) {
                if (f.first.as<std::string>() == "observation") {
                  return absl::InvalidArgumentError(
                      absl::StrCat(Where(path, f.first, key + ".sim.observation"),
                                   ": is set by the fleet (its top-level observation); remove it"));
                }
              }
            }
          }
        }
        YAML::Node copy = v.IsMap() ? YAML::Clone(v) : YAML::Node(YAML::NodeType::Map);
        (key == "replay" ? c.replay : key == "learner" ? c.learner : c.actor) = copy;
      } else {
        return absl::InvalidArgumentError(absl::StrCat(Where(path, kv.first, key),
                                                       ": unknown key (known: out_dir, agent, "
                                                       "observation, dds, replay, learner, actor, "
                                                       "prometheus)"));
      }
    }
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", e.what()));
  }
  return c;
}

}  // namespace rpl::cli
