// The fleet config of `rpl fleet up` (deploy/config/fleet.yaml): the fleet's own keys and one
// section per component, passed on to it with the keys the fleet sets itself.
#ifndef RPL_CLI_FLEET_CONFIG_H_
#define RPL_CLI_FLEET_CONFIG_H_

#include <string>

#include "absl/status/statusor.h"
#include "yaml-cpp/yaml.h"

namespace rpl::cli {

// The fleet config: every top-level key and the keys of each section that the fleet sets.
struct FleetConfig {
  std::string out_dir = "runs/fleet";
  std::string agent = "rpl";
  // The agents' state (SimConfig::observation), for every component: the replay's
  // observation, the learner's and the actors' sim.observation.
  std::string observation = "eco_assist";
  int domain_id = 0;
  YAML::Node replay = YAML::Node(YAML::NodeType::Map);
  YAML::Node learner = YAML::Node(YAML::NodeType::Map);
  YAML::Node actor = YAML::Node(YAML::NodeType::Map);
  bool prometheus = false;
  std::string prometheus_address = "127.0.0.1:9090";
};

// Reads `path` (empty: the defaults). InvalidArgument naming the file, line and key for an
// unknown key, a key of a section that the fleet sets itself, or a bad value.
absl::StatusOr<FleetConfig> LoadFleetConfig(const std::string& path);

}  // namespace rpl::cli

#endif  // RPL_CLI_FLEET_CONFIG_H_
