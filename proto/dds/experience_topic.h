// The experience topic as both of its ends open it: one participant on a domain, the topic
// "rpl_experience" (or a test's own name), and the QoS the writer and the reader must share
// (RELIABLE, KEEP_ALL). Used by actor/experience_writer and replay/dds_ingest. Also the
// acknowledgement topic that the replay service writes and the actors read.
#ifndef RPL_PROTO_DDS_EXPERIENCE_TOPIC_H_
#define RPL_PROTO_DDS_EXPERIENCE_TOPIC_H_

#include <string>

#include "absl/status/status.h"
#include "dds/dds.h"

namespace rpl::dds {

// An Unavailable status naming the DDS call and Cyclone's return code.
absl::Status DdsError(const char* call, dds_return_t rc);

// Creates the participant and the topic and returns the QoS for the caller's writer or reader
// (dds_delete_qos it). On error nothing is left open and the status names the failing call.
absl::Status OpenExperienceTopic(int domain_id, const std::string& topic,
                                 dds_duration_t max_blocking, dds_entity_t* participant,
                                 dds_entity_t* topic_entity, dds_qos_t** qos);

// The acknowledgement topic's name for an experience topic: `experience_topic` + "_ack"
// ("rpl_experience_ack").
std::string AckTopicName(const std::string& experience_topic);

// Creates the ExperienceAck topic `name` on `participant` and returns the QoS both ends use
// (RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 1; dds_delete_qos it). Unavailable naming the failing
// call on error.
absl::Status CreateAckTopic(dds_entity_t participant, const std::string& name,
                            dds_entity_t* topic_entity, dds_qos_t** qos);

}  // namespace rpl::dds

#endif  // RPL_PROTO_DDS_EXPERIENCE_TOPIC_H_
