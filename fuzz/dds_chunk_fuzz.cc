// The replay service's DDS reader: ExperienceChunk samples (proto/dds/experience.idl) as the
// reader could receive them, built from the fuzz bytes — vehicle ids (empty, 64 bytes, with a
// NUL inside), episodes and step numbers near 2^64, 0..4097 steps, observations of 0..17
// floats, any float bits (NaN, Inf, denormals), any gear integers — are validated
// (ValidateChunk) and run through the ingest's per-vehicle accounting and sequence building
// (ExperienceIngest::ProcessChunk) into a real table, several chunks per input.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include <fuzzer/FuzzedDataProvider.h>

#include "experience.h"  // generated from proto/dds/experience.idl
#include "fuzz/fuzz_util.h"
#include "replay/dds_ingest.h"
#include "replay/table.h"

namespace rpl::replay {

class ExperienceIngestFuzzPeer {
 public:
  // An ingest that was never Init()ed: no DDS entities, no reader thread.
  static std::unique_ptr<ExperienceIngest> Make(const IngestOptions& options, Table* table) {
    return std::unique_ptr<ExperienceIngest>(new ExperienceIngest(options, table));
  }
  static void Process(ExperienceIngest* ingest, const rpl_ExperienceChunk& chunk) {
    ingest->ProcessChunk(chunk);
  }
};

}  // namespace rpl::replay

namespace {

float ConsumeFloat(FuzzedDataProvider& in) {
  switch (in.ConsumeIntegralInRange<int>(0, 3)) {
    case 0: {  // any bit pattern
      const uint32_t bits = in.ConsumeIntegral<uint32_t>();
      float f;
      std::memcpy(&f, &bits, sizeof(f));
      return f;
    }
    case 1: {
      static constexpr float kSpecial[] = {std::numeric_limits<float>::quiet_NaN(),
                                           std::numeric_limits<float>::infinity(),
                                           -std::numeric_limits<float>::infinity(),
                                           std::numeric_limits<float>::max(),
                                           std::numeric_limits<float>::denorm_min(),
                                           -0.0f, 1.0f, -1.0f};
      return kSpecial[in.ConsumeIntegralInRange<int>(0, 7)];
    }
    default:
      return in.ConsumeFloatingPointInRange<float>(-1.0f, 1.0f);
  }
}

int32_t ConsumeSmallInt(FuzzedDataProvider& in) {
  return in.ConsumeBool() ? in.ConsumeIntegralInRange<int32_t>(-2, 3) : in.ConsumeIntegral<int32_t>();
}

uint64_t ConsumeStep(FuzzedDataProvider& in, uint64_t previous) {
  switch (in.ConsumeIntegralInRange<int>(0, 3)) {
    case 0:
      return in.ConsumeIntegral<uint64_t>();
    case 1:
      return std::numeric_limits<uint64_t>::max() - in.ConsumeIntegralInRange<uint64_t>(0, 64);
    default:  // near the previous chunk's: overlaps, duplicates, small gaps
      return previous + in.ConsumeIntegralInRange<uint64_t>(0, 40) - 20;
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using rpl::replay::ExperienceIngestFuzzPeer;
  FuzzedDataProvider in(data, size);
  rpl::replay::IngestOptions options;
  options.obs_size = in.ConsumeBool() ? 6 : 4;
  options.sequence_length = in.ConsumeIntegralInRange<int>(2, 5);
  rpl::replay::TableOptions table_options;
  table_options.max_size = 64;
  table_options.spec = {options.sequence_length, options.obs_size + 5};
  auto table = rpl::replay::Table::Create(table_options);
  rpl::fuzz::Check(table.ok(), "table options");
  auto ingest = ExperienceIngestFuzzPeer::Make(options, table->get());

  int64_t chunks = 0, steps_offered = 0;
  uint64_t first_step = 0;
  while (in.remaining_bytes() > 0 && chunks < 8) {
    rpl_ExperienceChunk chunk;
    std::memset(&chunk, 0, sizeof(chunk));
    std::string id = in.ConsumeBool() ? std::string("truck-") + char('0' + in.ConsumeIntegralInRange<int>(0, 2))
                                      : in.ConsumeRandomLengthString(sizeof(chunk.vehicle_id));
    std::memcpy(chunk.vehicle_id, id.data(), std::min(id.size(), sizeof(chunk.vehicle_id)));
    chunk.vehicle_id[sizeof(chunk.vehicle_id) - 1] = '\0';  // as the DDS reader delivers it
    chunk.episode = in.ConsumeBool() ? in.ConsumeIntegralInRange<uint64_t>(0, 2)
                                     : in.ConsumeIntegral<uint64_t>();
    chunk.first_step = first_step = ConsumeStep(in, first_step);
    chunk.policy_version = in.ConsumeIntegral<uint64_t>();
    uint32_t n = in.ConsumeIntegralInRange<uint32_t>(0, 12);
    if (in.ConsumeIntegralInRange<int>(0, 15) == 15) {  // 15, not 0: a spent input gives 0
      n = in.ConsumeIntegralInRange<uint32_t>(rpl_kMaxChunkSteps - 1, rpl_kMaxChunkSteps + 1);
    }
    std::vector<rpl_ExperienceStep> steps(n);
    std::vector<std::vector<float>> observations(n);
    for (uint32_t i = 0; i < n; ++i) {
      rpl_ExperienceStep& s = steps[i];
      std::memset(&s, 0, sizeof(s));
      const bool plain = i > 0 && in.remaining_bytes() == 0;  // out of bytes: a valid step
      uint32_t len = static_cast<uint32_t>(options.obs_size);
      if (!plain && in.ConsumeIntegralInRange<int>(0, 15) == 15) {
        len = in.ConsumeIntegralInRange<uint32_t>(0, rpl_kMaxObservationSize + 1);
      }
      observations[i].resize(len);
      for (float& f : observations[i]) f = plain ? 0.5f : ConsumeFloat(in);
      s.observation._length = s.observation._maximum = len;
      s.observation._buffer = len > 0 ? observations[i].data() : nullptr;
      if (plain) {
        s.action_gear = 1;
        continue;
      }
      s.source_torque_nm = ConsumeFloat(in);
      s.source_gear_change = ConsumeSmallInt(in);
      s.applied_torque_nm = ConsumeFloat(in);
      s.applied_gear_change = ConsumeSmallInt(in);
      s.action_torque = ConsumeFloat(in);
      s.action_gear = ConsumeSmallInt(in);
      s.log_prob = ConsumeFloat(in);
      s.reward = ConsumeFloat(in);
      for (float& t : s.reward_terms) t = in.ConsumeBool() ? 0.5f : ConsumeFloat(in);
      s.done = in.ConsumeIntegralInRange<int>(0, 7) == 0;
    }
    chunk.steps._length = chunk.steps._maximum = n;
    chunk.steps._buffer = n > 0 ? steps.data() : nullptr;
    (void)rpl::replay::ValidateChunk(chunk, options.obs_size);
    ExperienceIngestFuzzPeer::Process(ingest.get(), chunk);
    ++chunks;
    steps_offered += n;
  }

  const rpl::replay::IngestCounters c = ingest->counters();
  int64_t by_reason = 0;
  for (int64_t r : c.rejected_by_reason) by_reason += r;
  rpl::fuzz::Check(c.chunks_received == chunks, "chunks_received");
  rpl::fuzz::Check(c.chunks_rejected == by_reason, "chunks_rejected != sum of reasons");
  rpl::fuzz::Check(c.chunks_accepted + c.chunks_rejected <= chunks, "chunks_accepted");
  rpl::fuzz::Check(c.steps_accepted >= 0 && c.steps_accepted <= steps_offered, "steps_accepted");
  rpl::fuzz::Check(c.sequences_inserted == (*table)->inserts(), "sequences_inserted");
  int64_t vehicle_steps = 0;
  for (const auto& [id, v] : ingest->vehicle_counters()) vehicle_steps += v.steps_accepted;
  rpl::fuzz::Check(vehicle_steps == c.steps_accepted, "per-vehicle steps_accepted");
  return 0;
}
