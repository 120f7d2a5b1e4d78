// The telemetry topic as both of its ends open it: one participant on a domain, the topic
// "rpl_telemetry" (VehicleTelemetry samples, proto/dds/experience.idl; or a test's own name),
// and the QoS the writer and the readers must share: RELIABLE, KEEP_LAST 1 per vehicle (the key
// is vehicle_id), TRANSIENT_LOCAL, so that a reader that joins late (a dashboard, `rpl fleet`)
// gets the latest sample of every vehicle whose writer is still alive. Used by
// actor/telemetry_writer.
#ifndef RPL_PROTO_DDS_TELEMETRY_TOPIC_H_
#define RPL_PROTO_DDS_TELEMETRY_TOPIC_H_

#include <string>

#include "absl/status/status.h"
#include "dds/dds.h"

namespace rpl::dds {

// Creates the participant and the topic and returns the QoS for the caller's writer or reader
// (dds_delete_qos it). On error nothing is left open and the status names the failing call
// (Unavailable, see DdsError in experience_topic.h).
absl::Status OpenTelemetryTopic(int domain_id, const std::string& topic, dds_entity_t* participant,
                                dds_entity_t* topic_entity, dds_qos_t** qos);

}  // namespace rpl::dds

#endif  // RPL_PROTO_DDS_TELEMETRY_TOPIC_H_
