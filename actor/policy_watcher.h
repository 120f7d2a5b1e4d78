// The actor's side of policy delivery: the checks a verified version has to pass on this
// actor (agent kind, state, gearbox, age), the queue the watch thread fills, and the watch
// thread itself (Acme's variable client, for policy versions): it streams versions from the
// learner's PolicyService, verifies them, refuses what this actor cannot drive, queues the
// rest for the stepping thread, and reconnects with backoff.
#ifndef RPL_ACTOR_POLICY_WATCHER_H_
#define RPL_ACTOR_POLICY_WATCHER_H_

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/time/time.h"
#include "actor/actor_config.h"
#include "actor/policy_client.h"
#include "policy/controller.h"
#include "prometheus/counter.h"
#include "prometheus/family.h"

namespace rpl::actor {

// The checks of a verified version that depend on this actor: its agent kind, the state it
// reads (sim.observation) and its gearbox. The error carries the reason label and starts with
// "policy version N".
absl::Status CheckFitsActor(const FetchedPolicy& p, policy::AgentKind agent,
                            policy::ObservationMode observation, int num_gears);

// safety.max_policy_age_s: the error (reason expired) when the version is older than that.
absl::Status CheckAge(const FetchedPolicy& p, double max_policy_age_s);

// The verified versions the watch thread hands to the stepping thread.
class PolicyQueue {
 public:
  void Push(FetchedPolicy p) {
    std::lock_guard<std::mutex> lock(mu_);
    queue_.push_back(std::move(p));
  }
  std::optional<FetchedPolicy> Pop() {
    std::lock_guard<std::mutex> lock(mu_);
    if (queue_.empty()) return std::nullopt;
    FetchedPolicy p = std::move(queue_.front());
    queue_.pop_front();
    return p;
  }

 private:
  std::mutex mu_;
  std::deque<FetchedPolicy> queue_ ABSL_GUARDED_BY(mu_);
};

// The watch thread: streams versions, verifies them, queues the good ones; reconnects with
// backoff (100 ms doubling to 5 s) until Stop().
class PolicyWatcher {
 public:
  // Where a restarted actor stands (its state_dir's record): the version recorded as applied
  // and its weights' sha256, and whether the vehicles drive it (false: the record was damaged
  // or failed verification, so the same version with the same bytes is still to be queued).
  struct Resume {
    uint64_t version = 0;
    std::string weights_sha256;
    bool driving = false;
  };

  PolicyWatcher(const ActorConfig& config, policy::ObservationMode observation, int num_gears,
                PolicyQueue* queue, prometheus::Family<prometheus::Counter>* rejects,
                std::shared_ptr<const PolicyTrust> trust, const Resume& resume);
  ~PolicyWatcher() { Stop(); }

  // Connects the client and starts the watch thread.
  absl::Status Start();
  // Stops and joins the watch thread (idempotent).
  void Stop();

 private:
  bool stopping();
  // One line naming the version (the message starts with "policy version N") and the reason.
  void Reject(const std::string& reason, const std::string& why);
  // A version from the stream: checked, then queued or rejected. False: stop watching.
  bool OnPolicy(absl::StatusOr<FetchedPolicy> p);
  void Run();

  const ActorConfig& config_;
  const policy::ObservationMode observation_;
  const int num_gears_;
  PolicyQueue* const queue_;
  prometheus::Family<prometheus::Counter>* const rejects_;
  const std::shared_ptr<const PolicyTrust> trust_;
  std::unique_ptr<PolicyClient> client_;
  std::thread thread_;
  std::mutex mu_;
  std::condition_variable wake_;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  // Touched by the watch thread only. after_ starts at 0 even for a restarted actor, so that
  // the learner streams its current version and an older one is seen (and counted) as such.
  uint64_t after_ = 0, last_queued_ = 0;
  std::string last_queued_sha256_;
  bool want_same_ = false;
  absl::Duration backoff_ = absl::Milliseconds(100);
  std::set<std::string> rejected_;
};

}  // namespace rpl::actor

#endif  // RPL_ACTOR_POLICY_WATCHER_H_
