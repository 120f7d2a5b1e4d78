// The learner's checkpoint (learner/mpo_learner.h MpoLearner::Restore): DIR/networks.rplw and
// DIR/learner_state.bin, as rpl-learner and rpl train --resume read them. The first input
// byte picks the file that gets the rest of the input (even: learner_state.bin, odd:
// networks.rplw); the other is a valid file of the same small learner (obs 2, hidden {8}).
// Each is decoded as it is and with its checksum made right. On error nothing may change.
#include <cstddef>
#include <cstdint>
#include <filesystem>

#include "fuzz/fuzz_util.h"
#include "learner/mpo_learner.h"

namespace {

rpl::learner::MpoConfig SmallConfig() {
  rpl::learner::MpoConfig c;
  c.hidden_sizes = {8};
  c.num_samples = 4;
  c.seed = 3;
  return c;
}

struct Fixture {
  std::string networks, state;  // a valid checkpoint's files
  std::unique_ptr<rpl::learner::MpoLearner> learner;
  Fixture() {
    learner = *rpl::learner::MpoLearner::Create(2, SmallConfig(), false);
    const std::string dir = rpl::fuzz::ScratchDir() + "/valid_checkpoint";
    rpl::fuzz::Check(learner->Save(dir).ok(), "save");
    networks = rpl::fuzz::ReadFileOrDie(dir + "/networks.rplw");
    state = rpl::fuzz::ReadFileOrDie(dir + "/learner_state.bin");
  }
};

void Restore(Fixture* f, bool fuzz_networks, std::string_view bytes) {
  const std::string dir = rpl::fuzz::ScratchDir() + "/checkpoint";
  std::filesystem::create_directories(dir);
  rpl::fuzz::WriteScratch("checkpoint/networks.rplw", fuzz_networks ? bytes : f->networks);
  rpl::fuzz::WriteScratch("checkpoint/learner_state.bin", fuzz_networks ? f->state : bytes);
  const int64_t before = f->learner->num_updates();
  absl::Status s = f->learner->Restore(dir);
  if (s.ok()) {
    rpl::fuzz::Check(f->learner->num_updates() >= 0, "a restored learner with a negative update count");
    return;
  }
  {
    rpl::fuzz::Explain(s.ToString());
    rpl::fuzz::Check(!s.message().empty(), "an error without a message");
    rpl::fuzz::Check(f->learner->num_updates() == before, "a failed restore changed the learner");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static Fixture* f = new Fixture();
  if (size < 1) return 0;
  const bool fuzz_networks = data[0] & 1;
  const std::string_view bytes(reinterpret_cast<const char*>(data + 1), size - 1);
  Restore(f, fuzz_networks, bytes);
  if (bytes.size() >= 8) Restore(f, fuzz_networks, rpl::fuzz::WithFixedChecksum(bytes));
  return 0;
}
