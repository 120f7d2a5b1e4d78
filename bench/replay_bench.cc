#include "bench/replay_bench.h"

#include <stdlib.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "actor/experience_writer.h"
#include "bench/child_process.h"
#include "common/dds_loopback.h"
#include "replay/dds_ingest.h"
#include "replay/replay_client.h"
#include "replay/replay_service.h"
#include "replay/table.h"

namespace rpl::bench {
namespace {

using nlohmann::json;

constexpr int kObsSize = 6;  // the RPL agent's observation

double Seconds(absl::Duration d) { return absl::ToDoubleSeconds(d); }

// CPU seconds (user + system) of this process, or of its reaped children.
double CpuSeconds(int who) {
  rusage u{};
  getrusage(who, &u);
  auto s = [](const timeval& t) { return t.tv_sec + t.tv_usec / 1e6; };
  return s(u.ru_utime) + s(u.ru_stime);
}

// (a) The ingest of chunks from `publishers` processes.
absl::StatusOr<json> RunIngest(const ReplayBenchOptions& o, int domain,
                               const std::string& topic) {
  replay::TableOptions topt;
  topt.max_size = o.table_max_size;
  topt.spec = {16, kObsSize + 5};
  auto table = replay::Table::Create(topt);
  if (!table.ok()) return table.status();
  replay::IngestOptions io;
  io.domain_id = domain;
  io.topic = topic;
  io.obs_size = kObsSize;
  io.sequence_length = 16;
  io.max_samples_per_take = o.max_samples_per_take;
  auto ingest = replay::ExperienceIngest::Create(io, table->get());
  if (!ingest.ok()) return ingest.status();

  std::vector<ChildProcess> children;
  for (int i = 0; i < o.publishers; ++i) {
    auto c = ChildProcess::Start({o.rpl_binary, "bench", "replay-publisher", "--domain",
                                  std::to_string(domain), "--topic", topic, "--index", std::to_string(i),
                                  "--vehicles", std::to_string(o.vehicles_per_publisher),
                                  "--chunk-steps", std::to_string(o.chunk_steps), "--seconds",
                                  std::to_string(o.ingest_seconds)});
    if (!c.ok()) return c.status();
    children.push_back(std::move(*c));
  }
  for (int i = 0; i < o.publishers; ++i) {
    auto line = children[i].ReadLine(absl::Seconds(30));
    if (!line.ok() || *line != "ready") {
      return absl::UnavailableError(absl::StrCat(
          "publisher ", i, " did not get ready (", line.ok() ? *line : line.status().ToString(),
          ")"));
    }
  }
  // Every publisher is matched: start them together.
  const absl::Time t0 = absl::Now();
  const double cpu0 = CpuSeconds(RUSAGE_SELF), children_cpu0 = CpuSeconds(RUSAGE_CHILDREN);
  for (auto& c : children) c.Write("go\n");

  int64_t steps_written = 0, chunks_written = 0;
  double publisher_write_s = 0.0;
  std::vector<double> publisher_rates;
  for (int i = 0; i < o.publishers; ++i) {
    auto line = children[i].ReadLine(absl::Seconds(o.ingest_seconds + 40));
    if (!line.ok()) {
      return absl::UnavailableError(
          absl::StrCat("publisher ", i, " sent no report: ", line.status().ToString()));
    }
    json r = json::parse(*line, nullptr, false);
    if (r.is_discarded() || !r.contains("steps_written")) {
      return absl::UnavailableError(absl::StrCat("publisher ", i, " reported: ", *line));
    }
    steps_written += r["steps_written"].get<int64_t>();
    chunks_written += r["chunks_written"].get<int64_t>();
    publisher_write_s = std::max(publisher_write_s, r["write_seconds"].get<double>());
    publisher_rates.push_back(r["steps_written"].get<double>() / r["write_seconds"].get<double>());
  }
  // Wait for the ingest to take what the publishers had acknowledged (their acks come from the
  // reader's DDS stack, before the ingest thread processed the samples).
  absl::Time t_last = absl::Now();
  int64_t last_steps = -1;
  replay::IngestCounters c;
  const absl::Time give_up = absl::Now() + absl::Seconds(20);
  while (absl::Now() < give_up) {
    c = (*ingest)->counters();
    const int64_t seen = c.steps_accepted + c.duplicate_steps + c.missing_steps;
    if (c.steps_accepted != last_steps) {
      last_steps = c.steps_accepted;
      t_last = absl::Now();
    }
    if (seen >= steps_written) break;
    if (absl::Now() - t_last > absl::Seconds(3)) break;  // nothing more is coming
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  // This process's CPU (the ingest thread and Cyclone's receive threads; the poll loop above is
  // a few percent) and the publishers' (reaped below).
  const double ingest_cpu_s = CpuSeconds(RUSAGE_SELF) - cpu0;
  for (auto& ch : children) ch.Wait(absl::Seconds(10));
  const double publishers_cpu_s = CpuSeconds(RUSAGE_CHILDREN) - children_cpu0;
  const double window_s = Seconds(t_last - t0);
  (*ingest)->Stop();
  c = (*ingest)->counters();
  const replay::TableInfo info = (*table)->Info();
  return json{{"publishers", o.publishers},
              {"vehicles_per_publisher", o.vehicles_per_publisher},
              {"chunk_steps", o.chunk_steps},
              {"ingest_seconds", window_s},
              {"ingest_transitions_per_s", c.steps_accepted / window_s},
              {"ingest_chunks_per_s", c.chunks_accepted / window_s},
              {"ingest_sequences_per_s", c.sequences_inserted / window_s},
              {"publish_steps_per_s", steps_written / publisher_write_s},
              {"ingest_process_cpu_cores", ingest_cpu_s / window_s},
              {"ingest_cpu_ns_per_transition", 1e9 * ingest_cpu_s / std::max<int64_t>(1, c.steps_accepted)},
              {"publishers_cpu_cores", publishers_cpu_s / window_s},
              {"publishers_cpu_ns_per_transition",
               1e9 * publishers_cpu_s / std::max<int64_t>(1, steps_written)},
              {"steps_written", steps_written},
              {"chunks_written", chunks_written},
              {"steps_accepted", c.steps_accepted},
              {"chunks_accepted", c.chunks_accepted},
              {"chunks_rejected", c.chunks_rejected},
              {"sequences_inserted", c.sequences_inserted},
              {"insert_failures", c.insert_failures},
              {"missing_steps", c.missing_steps},
              {"duplicate_steps", c.duplicate_steps},
              {"lost_steps", steps_written - c.steps_accepted - c.duplicate_steps},
              {"vehicles", c.vehicles},
              {"table_evictions", info.evictions}};
}

// (b) ddsperf pub -> ddsperf sub, two processes.
absl::StatusOr<json> RunDdsperf(const ReplayBenchOptions& o, int domain) {
  const std::string d = std::to_string(domain);
  const int secs = std::max(1, static_cast<int>(o.ddsperf_seconds + 0.5));
  // The sub stops on its own 2 s after the pub: its stdout is a pipe, so ddsperf buffers it and
  // writes it out when it exits (a killed sub would lose it).
  auto sub = ChildProcess::Start({o.ddsperf, "-i", d, "-D", std::to_string(secs + 2), "sub"});
  if (!sub.ok()) return sub.status();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  auto pub = ChildProcess::Start({o.ddsperf, "-i", d, "-D", std::to_string(secs), "pub", "size",
                                  std::to_string(o.ddsperf_size)},
                                 /*discard_stdout=*/true);
  if (!pub.ok()) return pub.status();
  const int pub_rc = pub->Wait(absl::Seconds(secs + 20));
  if (pub_rc < 0) pub->Kill();
  const std::string out = sub->ReadAll(absl::Seconds(secs + 20));
  sub->Wait(absl::Seconds(5));
  sub->Kill();
  // "[pid] 1.036  size 412 total 156686 lost 0 delta 156686 lost 0 rate 151.27 kS/s ..."
  static const std::regex line(
      R"(size (\d+) total (\d+) lost (\d+) delta (\d+) lost (\d+) rate ([0-9.]+) kS/s)");
  std::vector<double> rates;
  int64_t total = 0, lost = 0, size = 0;
  for (auto it = std::sregex_iterator(out.begin(), out.end(), line); it != std::sregex_iterator();
       ++it) {
    size = std::stoll((*it)[1]);
    total = std::stoll((*it)[2]);
    lost = std::stoll((*it)[3]);
    if (std::stoll((*it)[4]) > 0) rates.push_back(std::stod((*it)[6]) * 1000.0);
  }
  if (rates.empty()) {
    return absl::UnavailableError(absl::StrCat("ddsperf sub printed no rate (pub exit ", pub_rc,
                                               "): ", out.substr(0, 400)));
  }
  // Drop the first and last second (ramp-up, the pub leaving) when there are enough.
  if (rates.size() >= 4) rates = std::vector<double>(rates.begin() + 1, rates.end() - 1);
  std::vector<double> sorted = rates;
  std::sort(sorted.begin(), sorted.end());
  return json{{"ddsperf_samples_per_s", sorted[sorted.size() / 2]},
              {"ddsperf_samples_per_s_max", sorted.back()},
              {"ddsperf_sample_bytes", size},
              {"ddsperf_mbit_per_s", sorted[sorted.size() / 2] * size * 8 / 1e6},
              {"ddsperf_total_samples", total},
              {"ddsperf_lost_samples", lost},
              {"ddsperf_seconds", secs}};
}

// (c) Batches to the learner over gRPC.
absl::StatusOr<json> RunSample(const ReplayBenchOptions& o) {
  replay::TableOptions topt;
  topt.max_size = o.sample_table_sequences;
  topt.spec = {o.sample_sequence_length, o.sample_width};
  auto table = replay::Table::Create(topt);
  if (!table.ok()) return table.status();
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  for (int64_t i = 0; i < o.sample_table_sequences; ++i) {
    replay::Sequence s;
    s.source = absl::StrCat("veh", i % 1000);
    s.length = o.sample_sequence_length;
    s.width = o.sample_width;
    s.data.resize(static_cast<size_t>(s.length) * s.width);
    for (float& v : s.data) v = u(rng);
    if (absl::Status st = (*table)->TryInsert(std::move(s)); !st.ok()) return st;
  }
  auto server = replay::ReplayServer::Start(table->get(), nullptr, {});
  if (!server.ok()) return server.status();
  auto client = replay::ReplayClient::Create({.server_address = (*server)->address()});
  if (!client.ok()) return client.status();
  if (absl::Status st = (*client)->StartSampling(o.sample_batch_transitions,
                                                 o.sample_sequence_length, o.sample_width);
      !st.ok()) {
    return st;
  }
  size_t batch_floats = 0;
  int sequences = 0;
  // Warm-up: connection, first batches.
  const absl::Time warm_end = absl::Now() + absl::Milliseconds(500);
  while (absl::Now() < warm_end) {
    auto b = (*client)->Next();
    if (!b.ok()) return b.status();
    batch_floats = b->data.size();
    sequences = b->num_sequences;
  }
  int64_t batches = 0;
  const absl::Time t0 = absl::Now(), end = t0 + absl::Seconds(o.sample_seconds);
  absl::Time now = t0;
  while (now < end) {
    auto b = (*client)->Next();
    if (!b.ok()) return b.status();
    ++batches;
    now = absl::Now();
  }
  const double secs = Seconds(now - t0);
  (*client)->Cancel();
  (*server)->Shutdown();
  const int transitions_per_batch = sequences * (o.sample_sequence_length - 1);
  return json{{"sample_batches_per_s", batches / secs},
              {"sample_transitions_per_s", batches * double(sequences) *
                                               o.sample_sequence_length / secs},
              {"sample_batch_transitions", sequences * o.sample_sequence_length},
              {"sample_batch_sequences", sequences},
              {"sample_batch_td_transitions", transitions_per_batch},
              {"sample_batch_mb", batch_floats * sizeof(float) / 1e6},
              {"sample_mb_per_s", batches * double(batch_floats) * sizeof(float) / 1e6 / secs},
              {"sample_batches", batches},
              {"sample_seconds", secs},
              {"sample_sequence_length", o.sample_sequence_length},
              {"sample_width", o.sample_width}};
}

}  // namespace

absl::Status ReplayBenchOptions::Validate() const {
  if (publishers < 1 || publishers > 40) {
    return absl::InvalidArgumentError(absl::StrCat("publishers (", publishers, ") has to be 1..40"));
  }
  if (vehicles_per_publisher < 1) return absl::InvalidArgumentError("vehicles has to be >= 1");
  if (chunk_steps < 1 || chunk_steps > 4096) {
    return absl::InvalidArgumentError(absl::StrCat("chunk_steps (", chunk_steps, ") has to be 1..4096"));
  }
  if (!(ingest_seconds > 0) || !(sample_seconds > 0) || !(ddsperf_seconds > 0)) {
    return absl::InvalidArgumentError("seconds have to be > 0");
  }
  if (sample_batch_transitions < sample_sequence_length || sample_sequence_length < 2) {
    return absl::InvalidArgumentError("batch transitions have to be >= the sequence length >= 2");
  }
  if (domain_id < 0 || domain_id > 229) return absl::InvalidArgumentError("domain has to be 0..229");
  return absl::OkStatus();
}

absl::StatusOr<json> RunReplayBench(const ReplayBenchOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  ReplayBenchOptions o = options;
  if (o.rpl_binary.empty()) o.rpl_binary = std::filesystem::read_symlink("/proc/self/exe");
  const int domain = o.domain_id > 0 ? o.domain_id : 1 + static_cast<int>(getpid() % 228);
  auto tmp = TempDir::Create("rpl-bench-replay");
  if (!tmp.ok()) return tmp.status();
  std::string config = o.dds_config;
  if (config.empty()) {
    config = tmp->path() + "/cyclonedds.xml";
    std::ofstream(config) << rpl::kLoopbackDdsConfig;
  }
  setenv("CYCLONEDDS_URI", config.c_str(), 1);  // for us and every child

  json j = {{"benchmark", "replay"},
            {"dds_domain", domain},
            {"dds_config", o.dds_config.empty() ? "loopback" : o.dds_config},
            {"cores", std::thread::hardware_concurrency()}};
  if (o.run_ingest) {
    // A topic of this run's own: nothing else on the machine shares it, even on this domain.
    auto r = RunIngest(o, domain, absl::StrCat("rpl_bench_experience_", getpid()));
    if (!r.ok()) return r.status();
    j.update(*r);
  }
  if (o.run_ddsperf && !o.ddsperf.empty() && access(o.ddsperf.c_str(), X_OK) != 0) {
    j["ddsperf_status"] = "not run: " + o.ddsperf + " is not an executable";
  } else if (o.run_ddsperf && !o.ddsperf.empty()) {
    auto r = RunDdsperf(o, domain % 229 + 1);
    if (!r.ok()) return r.status();
    j.update(*r);
  }
  if (o.run_sample) {
    auto r = RunSample(o);
    if (!r.ok()) return r.status();
    j.update(*r);
  }
  return j;
}

int RunReplayPublisher(const ReplayPublisherOptions& o) {
  actor::ExperienceWriterOptions wo;
  wo.domain_id = o.domain_id;
  wo.topic = o.topic;
  wo.chunk_steps = o.chunk_steps;
  wo.match_timeout = absl::Seconds(o.match_timeout_s);
  auto writer = actor::ExperienceWriter::Create(wo);
  if (!writer.ok()) {
    std::fprintf(stderr, "replay-publisher: %s\n", writer.status().ToString().c_str());
    return 1;
  }
  if (!(*writer)->WaitForReader(absl::Seconds(o.match_timeout_s))) {
    std::fprintf(stderr, "replay-publisher: no reader matched\n");
    return 1;
  }
  // Valid chunks, one per vehicle, renumbered as they go.
  std::vector<actor::ExperienceChunkRecord> chunks(o.vehicles);
  std::mt19937 rng(static_cast<unsigned>(o.index) + 1);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (int v = 0; v < o.vehicles; ++v) {
    auto& c = chunks[v];
    c.vehicle_id = absl::StrCat("pub", o.index, "-veh", v);
    c.policy_version = 1;
    c.steps.resize(o.chunk_steps);
    for (auto& s : c.steps) {
      s.observation.resize(kObsSize);
      for (float& x : s.observation) x = u(rng) * 2 - 1;
      s.source_torque_nm = 1000 * u(rng);
      s.applied_torque_nm = s.source_torque_nm;
      s.action_torque = u(rng) * 2 - 1;
      s.action_gear = static_cast<int>(u(rng) * 2.99f);
      s.log_prob = -u(rng);
      for (float& t : s.reward_terms) t = u(rng);
      s.reward = -s.reward_terms[0] - s.reward_terms[2];
    }
  }
  std::printf("ready\n");
  std::fflush(stdout);
  char go[16];
  if (std::fgets(go, sizeof(go), stdin) == nullptr) return 1;
  const absl::Time t0 = absl::Now(), end = t0 + absl::Seconds(o.seconds);
  std::vector<uint64_t> next(o.vehicles, 0);
  int64_t chunks_written = 0, steps_written = 0;
  while (absl::Now() < end) {
    for (int v = 0; v < o.vehicles; ++v) {
      chunks[v].first_step = next[v];
      if (absl::Status s = (*writer)->WriteChunk(chunks[v]); !s.ok()) {
        std::fprintf(stderr, "replay-publisher: %s\n", s.ToString().c_str());
        return 1;
      }
      next[v] += o.chunk_steps;
      ++chunks_written;
      steps_written += o.chunk_steps;
    }
  }
  const double write_s = Seconds(absl::Now() - t0);
  absl::Status acked = (*writer)->WaitForAcks(absl::Seconds(30));
  nlohmann::json r = {{"steps_written", steps_written},
                      {"chunks_written", chunks_written},
                      {"write_seconds", write_s},
                      {"acked", acked.ok()}};
  std::printf("%s\n", r.dump().c_str());
  std::fflush(stdout);
  return acked.ok() ? 0 : 1;
}

}  // namespace rpl::bench
