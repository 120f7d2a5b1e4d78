#include "actor/actor_metrics.h"

#include "common/metrics.h"

namespace rpl::actor {

ActorMetrics::ActorMetrics(prometheus::Registry& r)
    : cycle_mpg(GaugeFamily(r, "rpl_vehicle_cycle_mpg",
                            "MPG (miles per US gallon) of the vehicle's last completed cycle")),
      running_mpg(GaugeFamily(r, "rpl_vehicle_running_mpg",
                              "Miles per US gallon over everything the vehicle drove")),
      baseline_mpg(GaugeFamily(r, "rpl_vehicle_baseline_mpg",
                               "MPG of the source policy alone on the vehicle's route (the "
                               "vehicle's own parameters, no lead noise), computed at start-up")),
      accel_rmse(GaugeFamily(r, "rpl_vehicle_accel_rmse_mps2",
                             "RMS acceleration error of the last completed cycle, m/s^2")),
      shifts(CounterFamily(r, "rpl_vehicle_shifts_total", "Gear shifts of the vehicle")),
      policy_version(GaugeFamily(r, "rpl_vehicle_policy_version",
                                 "Policy version acting on the vehicle (0: the source alone)")),
      steps(CounterFamily(r, "rpl_vehicle_steps_total", "Control steps the vehicle drove")),
      episodes(CounterFamily(r, "rpl_vehicle_episodes_total",
                             "Episodes the vehicle finished, by kind (train, eval)")),
      experience_steps(CounterFamily(r, "rpl_vehicle_experience_steps_total",
                                     "Steps handed to the experience writer (the vehicle's "
                                     "published step count)")),
      versions_applied(
          CounterFamily(r, "rpl_actor_policy_versions_applied_total", "Policy versions applied")
              .Add({})),
      rejects(CounterFamily(r, "rpl_actor_policy_rejects_total",
                            "Policy versions rejected, by reason (signature, digest, shape, "
                            "finiteness, agent kind, observation, gearbox, version order, age)")),
      clamps(CounterFamily(r, "rpl_actor_safety_clamps_total",
                           "Vehicle commands the safety envelope changed, by bound (residual, "
                           "torque, gear, driver: the driver's braking floor)")),
      peak_torque(GaugeFamily(r, "rpl_actor_peak_torque_nm",
                              "Largest |wheel torque| since start, N*m, by what: applied (the "
                              "command after the safety envelope), residual (what the policy "
                              "added to the source, after safety.max_residual_torque_nm)")),
      fallback(GaugeFamily(r, "rpl_actor_policy_fallback",
                           "1 while the vehicles drive the source policy because the policy "
                           "outlived safety.max_policy_age_s")
                   .Add({})),
      fallbacks(CounterFamily(r, "rpl_actor_policy_fallbacks_total",
                              "Times the vehicles fell back to the source policy (policy "
                              "older than safety.max_policy_age_s)")
                    .Add({})),
      actor_version(
          GaugeFamily(r, "rpl_actor_policy_version", "Policy version applied last (0: none)")
              .Add({})),
      restored_version(GaugeFamily(r, "rpl_actor_policy_restored_version",
                                   "Policy version restored from state_dir at start and driven "
                                   "from the first step (0: none)")
                           .Add({})),
      state_write_errors(CounterFamily(r, "rpl_actor_policy_state_write_errors_total",
                                       "Applied policy versions that could not be recorded "
                                       "in state_dir")
                             .Add({})),
      steps_per_second(GaugeFamily(r, "rpl_actor_steps_per_second",
                                   "Vehicle steps per second of wall time, all vehicles")
                           .Add({})),
      backpressure_waits(&CounterFamily(r, "rpl_actor_experience_backpressure_waits_total",
                                        "Experience writes that blocked for the writer's "
                                        "max_blocking because the replay service was behind")
                              .Add({})),
      resent_steps(&CounterFamily(r, "rpl_actor_experience_resent_steps_total",
                                  "Experience steps written again from the resend buffer "
                                  "(after a replay restart or reconnect, or an ack stall)")
                        .Add({})),
      dropped_steps(&CounterFamily(r, "rpl_actor_experience_dropped_steps_total",
                                   "Experience steps given up (0: a full resend buffer makes "
                                   "the vehicles wait instead)")
                         .Add({})),
      resend_buffer(&GaugeFamily(r, "rpl_actor_resend_buffer_steps",
                                 "Experience steps written but not yet acknowledged durable "
                                 "by the replay service")
                         .Add({})) {}

}  // namespace rpl::actor
