// The Prometheus series of rpl-actor (docs/observability.md lists them): the actor's own and
// each vehicle's families, registered once at start-up.
#ifndef RPL_ACTOR_ACTOR_METRICS_H_
#define RPL_ACTOR_ACTOR_METRICS_H_

#include "prometheus/counter.h"
#include "prometheus/family.h"
#include "prometheus/gauge.h"
#include "prometheus/registry.h"

namespace rpl::actor {

// The metrics of the actor and of each vehicle.
struct ActorMetrics {
  explicit ActorMetrics(prometheus::Registry& r);

  prometheus::Family<prometheus::Gauge>& cycle_mpg;
  prometheus::Family<prometheus::Gauge>& running_mpg;
  prometheus::Family<prometheus::Gauge>& baseline_mpg;
  prometheus::Family<prometheus::Gauge>& accel_rmse;
  prometheus::Family<prometheus::Counter>& shifts;
  prometheus::Family<prometheus::Gauge>& policy_version;
  prometheus::Family<prometheus::Counter>& steps;
  prometheus::Family<prometheus::Counter>& episodes;
  prometheus::Family<prometheus::Counter>& experience_steps;
  prometheus::Counter& versions_applied;
  prometheus::Family<prometheus::Counter>& rejects;
  prometheus::Family<prometheus::Counter>& clamps;
  prometheus::Family<prometheus::Gauge>& peak_torque;
  prometheus::Gauge& fallback;
  prometheus::Counter& fallbacks;
  prometheus::Gauge& actor_version;
  prometheus::Gauge& restored_version;
  prometheus::Counter& state_write_errors;
  prometheus::Gauge& steps_per_second;
  prometheus::Counter* backpressure_waits;
  prometheus::Counter* resent_steps;
  prometheus::Counter* dropped_steps;
  prometheus::Gauge* resend_buffer;
};

}  // namespace rpl::actor

#endif  // RPL_ACTOR_ACTOR_METRICS_H_
