#include "actor/telemetry_writer.h"

#include <cstring>

#include "absl/strings/str_cat.h"
#include "dds/dds.h"
#include "experience.h"
#include "experience_topic.h"
#include "telemetry_topic.h"

namespace rpl::actor {

absl::StatusOr<std::unique_ptr<TelemetryWriter>> TelemetryWriter::Create(int domain_id,
                                                                         const std::string& topic) {
  if (domain_id < 0 || domain_id > 230) {
    return absl::InvalidArgumentError(
        absl::StrCat("domain_id (", domain_id, ") has to be in 0..230"));
  }
  if (topic.empty()) return absl::InvalidArgumentError("telemetry topic has to be non-empty");
  std::unique_ptr<TelemetryWriter> w(new TelemetryWriter());
  dds_qos_t* qos = nullptr;
  if (absl::Status s =
          dds::OpenTelemetryTopic(domain_id, topic, &w->participant_, &w->topic_, &qos);
      !s.ok()) {
    return s;
  }
  w->writer_ = dds_create_writer(w->participant_, w->topic_, qos, nullptr);
  dds_delete_qos(qos);
  if (w->writer_ < 0) return dds::DdsError("dds_create_writer", w->writer_);
  return w;
}

TelemetryWriter::~TelemetryWriter() {
  if (participant_ > 0) dds_delete(participant_);
}

absl::Status TelemetryWriter::Write(const VehicleTelemetryRecord& r) {
  rpl_VehicleTelemetry sample;
  std::memset(&sample, 0, sizeof(sample));
  if (r.vehicle_id.empty() || r.vehicle_id.size() >= sizeof(sample.vehicle_id)) {
    return absl::InvalidArgumentError(absl::StrCat("vehicle id '", r.vehicle_id, "' has to be 1..",
                                                   sizeof(sample.vehicle_id) - 1, " bytes"));
  }
  std::memcpy(sample.vehicle_id, r.vehicle_id.data(), r.vehicle_id.size());
  sample.policy_version = r.policy_version;
  sample.last_cycle_mpg = r.last_cycle_mpg;
  sample.running_mpg = r.running_mpg;
  sample.accel_rmse_mps2 = r.accel_rmse_mps2;
  sample.shifts = r.shifts;
  sample.time_s = r.time_s;
  if (dds_return_t rc = dds_write(writer_, &sample); rc < 0) return dds::DdsError("dds_write", rc);
  ++samples_written_;
  return absl::OkStatus();
}

}  // namespace rpl::actor
