// An actor: a group of simulated trucks in one process, stepped as one batched fleet_sim::Fleet,
// driving on the source policy plus the residual policy the learner publishes.
//
// Each vehicle ("<actor_id>-v<i>") drives its own route with its own lead-vehicle noise seeds
// and its own mass, rolling resistance and drag (drawn deterministically from `seed` and
// `actor_id` within sim.fleet's ranges). Its episodes (one route each) are training drives
// (actions sampled from the policy, lead noise on when `noise`, every step handed to the DDS
// experience writer) except every eval_every_episodes-th one, an evaluation drive (the policy's
// mode, no noise, no experience). Until a valid policy version arrives (or with
// policy_address empty) the vehicles drive the source policy alone and still write experience:
// action = zero residual and keep gear (RPL; the RL agent records the source action in its own
// scale), log_prob 0, the behaviour being deterministic.
//
// A watch thread streams published versions (actor::PolicyClient::Watch, reconnecting with
// backoff while the learner is down or restarts) and queues every verified version of the
// configured agent kind; the stepping thread applies queued versions in order between steps,
// one per step, so every version acts for at least one step. A version is rejected when its
// signature does not verify under policy_public_keys (or it is unsigned and signatures are
// required), its digest, shape or finiteness check fails, it is of the other agent kind or was
// trained for another gearbox, it is not newer than the version last accepted (versions only
// go up; a rollback is a new, higher, signed version carrying older weights), the same number
// arrives with other bytes, or it is older than safety.max_policy_age_s. Each rejection is
// counted in rpl_actor_policy_rejects_total{reason} and logged once on stderr with the version
// and the reason; the vehicles keep the last good version (or the source policy). Every
// command passes the safety envelope (actor/safety_envelope.h) before it reaches the truck, and
// a policy that outlives max_policy_age_s is dropped for the source policy. The residual gate
// is the published policy's residual_active. The residual of every vehicle comes from one
// batched forward pass per step (policy::ActionDistributions). With state_dir the last applied
// version is kept on disk and, verified again, driven from the first step after a restart
// (actor/policy_state.h).
#ifndef RPL_ACTOR_ACTOR_H_
#define RPL_ACTOR_ACTOR_H_

#include <atomic>
#include <functional>
#include <string>

#include "absl/status/status.h"
#include "actor/actor_config.h"

namespace rpl::actor {

// Runs the actor until every vehicle has driven max_episodes episodes or `*stop` becomes true
// (checked every step; nullptr: never), then flushes the experience writer and waits (up to
// 5 s) for the replay service to acknowledge, and returns OK. Before driving it waits for a
// matched experience reader (a replay service) on the topic, as long as it takes (or until
// stopped). Lines for the user go to `print` (default: stdout, flushed):
//   "metrics on HOST:PORT" once the endpoint serves;
//   "baseline VEHICLE mpg M" per vehicle, right after: the MPG of the source policy alone on
//     the vehicle's route (its own parameters, no lead noise), simulated once at start-up and
//     exported as rpl_vehicle_baseline_mpg{vehicle} (an evaluation drive on policy version 0
//     gives exactly this MPG);
//   "restored policy version N from FILE" when state_dir holds a good record (before the
//     first step);
//   "first step policy_version V after_ms T" once, at the first step: the version it drives
//     (0: the source alone) and the milliseconds since RunActor was called;
//   "applied policy version N" each time a version is applied;
//   "episode VEHICLE N KIND mpg M accel_rmse_mps2 R shifts S policy_version V" per finished
//     episode (KIND train or eval);
//   "final VEHICLE steps S experience_steps E episodes N" per vehicle at the end.
// Errors: InvalidArgument (bad config or route), Unavailable (metrics address or DDS),
// FailedPrecondition (state_dir cannot be created or written), and
// runtime failures of the simulator or the experience writer. An unreachable learner is not an
// error: the watch thread retries until the actor stops.
absl::Status RunActor(const ActorConfig& config, const std::atomic<bool>* stop,
                      const std::function<void(const std::string& line)>& print = {});

}  // namespace rpl::actor

#endif  // RPL_ACTOR_ACTOR_H_
