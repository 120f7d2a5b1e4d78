// The vehicle side of the telemetry stream: publishes VehicleTelemetry samples
// (proto/dds/experience.idl) on topic "rpl_telemetry", one per vehicle per finished driving
// cycle, with the topic's shared QoS (proto/dds/telemetry_topic.h: RELIABLE, KEEP_LAST 1 per
// vehicle, TRANSIENT_LOCAL). Writes never wait for a reader: telemetry with nobody listening
// is dropped.
//
// Not thread-safe: one thread uses a writer.
#ifndef RPL_ACTOR_TELEMETRY_WRITER_H_
#define RPL_ACTOR_TELEMETRY_WRITER_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace rpl::actor {

// One sample, field for field as VehicleTelemetry (see there for the meaning of each field).
struct VehicleTelemetryRecord {
  std::string vehicle_id;  // 1..64 bytes
  uint64_t policy_version = 0;
  double last_cycle_mpg = 0.0;
  double running_mpg = 0.0;
  double accel_rmse_mps2 = 0.0;
  uint32_t shifts = 0;
  double time_s = 0.0;
};

class TelemetryWriter {
 public:
  // Creates a participant on `domain_id` (0..230), the topic and the writer. Errors:
  // InvalidArgument (bad domain or empty topic), Unavailable naming the DDS call that failed.
  static absl::StatusOr<std::unique_ptr<TelemetryWriter>> Create(int domain_id,
                                                                 const std::string& topic);
  TelemetryWriter(const TelemetryWriter&) = delete;
  TelemetryWriter& operator=(const TelemetryWriter&) = delete;
  ~TelemetryWriter();  // deletes the participant and everything under it

  // Writes one sample. InvalidArgument for a vehicle id outside 1..64 bytes; Unavailable when
  // the write fails.
  absl::Status Write(const VehicleTelemetryRecord& record);
  int64_t samples_written() const { return samples_written_; }

 private:
  TelemetryWriter() = default;
  int32_t participant_ = 0, topic_ = 0, writer_ = 0;
  int64_t samples_written_ = 0;
};

}  // namespace rpl::actor

#endif  // RPL_ACTOR_TELEMETRY_WRITER_H_
