#include "experience_topic.h"

#include "absl/strings/str_cat.h"
#include "experience.h"

namespace rpl::dds {

absl::Status DdsError(const char* call, dds_return_t rc) {
  return absl::UnavailableError(absl::StrCat(call, " failed: ", dds_strretcode(rc)));
}

absl::Status OpenExperienceTopic(int domain_id, const std::string& topic,
                                 dds_duration_t max_blocking, dds_entity_t* participant,
                                 dds_entity_t* topic_entity, dds_qos_t** qos) {
  *participant = dds_create_participant(static_cast<dds_domainid_t>(domain_id), nullptr, nullptr);
  if (*participant < 0) return DdsError("dds_create_participant", *participant);
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, max_blocking);
  dds_qset_history(q, DDS_HISTORY_KEEP_ALL, 0);
  *topic_entity = dds_create_topic(*participant, &rpl_ExperienceChunk_desc, topic.c_str(), q, nullptr);
  if (*topic_entity < 0) {
    const dds_return_t rc = *topic_entity;
    dds_delete_qos(q);
    dds_delete(*participant);
    *participant = 0;
    return DdsError("dds_create_topic", rc);
  }
  *qos = q;
  return absl::OkStatus();
}

std::string AckTopicName(const std::string& experience_topic) {
  return experience_topic + "_ack";
}

absl::Status CreateAckTopic(dds_entity_t participant, const std::string& name,
                            dds_entity_t* topic_entity, dds_qos_t** qos) {
  dds_qos_t* q = dds_create_qos();
  dds_qset_reliability(q, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_durability(q, DDS_DURABILITY_TRANSIENT_LOCAL);
  dds_qset_history(q, DDS_HISTORY_KEEP_LAST, 1);
  *topic_entity = dds_create_topic(participant, &rpl_ExperienceAck_desc, name.c_str(), q, nullptr);
  if (*topic_entity < 0) {
    const dds_return_t rc = *topic_entity;
    dds_delete_qos(q);
    return DdsError("dds_create_topic", rc);
  }
  *qos = q;
  return absl::OkStatus();
}

}  // namespace rpl::dds
