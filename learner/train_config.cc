// rpl train's config: TrainConfig::Validate and the YAML loaders (train.h).

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "common/yaml_config.h"
#include "learner/train.h"

namespace rpl::learner {
namespace {

absl::Status Positive(const char* field, double v) {
  return v > 0 ? absl::OkStatus()
               : absl::InvalidArgumentError(absl::StrCat(field, " (", v, ") must be > 0"));
}

}  // namespace

absl::Status TrainConfig::Validate() const {
  RETURN_IF_ERROR(sim.Validate());
  RETURN_IF_ERROR(controller.Validate());
  RETURN_IF_ERROR(mpo.Validate());
  RETURN_IF_ERROR(Positive("cycles", cycles));
  RETURN_IF_ERROR(Positive("learn_every_steps", learn_every_steps));
  RETURN_IF_ERROR(Positive("updates_per_learn", updates_per_learn));
  RETURN_IF_ERROR(Positive("batch_transitions", batch_transitions));
  if (sequence_length < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("sequence_length (", sequence_length, ") must be >= 2"));
  }
  RETURN_IF_ERROR(Positive("replay_max_sequences", replay_max_sequences));
  RETURN_IF_ERROR(Positive("min_replay_sequences", min_replay_sequences));
  if (min_replay_sequences > replay_max_sequences) {
    return absl::InvalidArgumentError("min_replay_sequences must be <= replay_max_sequences");
  }
  RETURN_IF_ERROR(gate.Validate());
  if (mpo.reward_center != 0.0 && controller.decision_steps > 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "mpo.reward_center (", mpo.reward_center,
        ") is per plant step and controller.decision_steps (", controller.decision_steps,
        ") stores several steps' reward per transition: use one of them"));
  }
  if (train_vehicles < 1 || train_vehicles > 256) {
    return absl::InvalidArgumentError(
        absl::StrCat("train_vehicles (", train_vehicles, ") must be in [1, 256]"));
  }
  RETURN_IF_ERROR(Positive("checkpoint_every", checkpoint_every));
  RETURN_IF_ERROR(Positive("final_eval_runs", final_eval_runs));
  RETURN_IF_ERROR(Positive("eval_runs", eval_runs));
  RETURN_IF_ERROR(Positive("select_max_accel_rmse", select_max_accel_rmse));
  RETURN_IF_ERROR(Positive("select_max_shift_ratio", select_max_shift_ratio));
  if (publish_every_updates < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("publish_every_updates (", publish_every_updates, ") must be >= 0 (0: off)"));
  }
  return absl::OkStatus();
}

void ReadControllerConfig(YamlSection controller, policy::ControllerConfig* c) {
  controller.Read("rl_torque_scale_nm", &c->rl_torque_scale_nm);
  controller.Read("rpl_torque_scale_nm", &c->rpl_torque_scale_nm);
  controller.Read("speed_scale_mps", &c->speed_scale_mps);
  controller.Read("accel_scale_mps2", &c->accel_scale_mps2);
  controller.Read("source_torque_scale_nm", &c->source_torque_scale_nm);
  controller.Read("decision_steps", &c->decision_steps);
}

void ReadMpoConfig(YamlSection mpo, MpoConfig* c) {
  mpo.Read("hidden_sizes", &c->hidden_sizes);
  mpo.Read("actor_learning_rate", &c->actor_learning_rate);
  mpo.Read("critic_learning_rate", &c->critic_learning_rate);
  mpo.Read("dual_learning_rate", &c->dual_learning_rate);
  mpo.Read("discount", &c->discount);
  mpo.Read("reward_center", &c->reward_center);
  mpo.Read("retrace_lambda", &c->retrace_lambda);
  mpo.Read("num_samples", &c->num_samples);
  mpo.Read("epsilon", &c->epsilon);
  mpo.Read("epsilon_mean", &c->epsilon_mean);
  mpo.Read("epsilon_std", &c->epsilon_std);
  mpo.Read("epsilon_gear", &c->epsilon_gear);
  mpo.Read("initial_temperature", &c->initial_temperature);
  mpo.Read("initial_alpha_mean", &c->initial_alpha_mean);
  mpo.Read("initial_alpha_std", &c->initial_alpha_std);
  mpo.Read("initial_alpha_gear", &c->initial_alpha_gear);
  mpo.Read("target_update_period", &c->target_update_period);
  mpo.Read("num_critics", &c->num_critics);
  mpo.Read("max_grad_norm", &c->max_grad_norm);
  mpo.Read("initial_std", &c->initial_std);
  mpo.Read("initial_keep_gear_logit", &c->initial_keep_gear_logit);
  mpo.Read("min_std", &c->policy.min_std);
  mpo.Read("max_std", &c->policy.max_std);
  mpo.Read("gear_temperature", &c->gear_temperature);
  mpo.Read("min_gear_temperature_scale", &c->min_gear_temperature_scale);
  mpo.Read("min_temperature", &c->min_temperature);
  mpo.Read("min_alpha", &c->min_alpha);
  mpo.Read("source_gear_logit", &c->policy.source_gear_logit);
  std::string head = policy::GearHeadName(c->policy.gear_head);
  mpo.Read("gear_residual", &head);
  // An unknown name is reported by MpoConfig::Validate (gear_residual_name).
  auto parsed = policy::ParseGearHead(head);
  if (parsed.ok()) {
    c->policy.gear_head = *parsed;
  } else {
    c->gear_residual_error = std::string(parsed.status().message());
  }
}

absl::Status ReadGateOptions(YamlSection root, GateOptions* g) {
  root.Read("critic_loss_threshold", &g->critic_loss_threshold);
  root.Read("critic_loss_ema_rate", &g->critic_loss_ema_rate);
  int min_updates = static_cast<int>(g->min_updates);
  root.Read("gate_min_updates", &min_updates);
  g->min_updates = min_updates;
  std::string test = GateTestName(g->test);
  root.Read("gate_test", &test);
  ASSIGN_OR_RETURN(g->test, ParseGateTest(test));
  return absl::OkStatus();
}

absl::StatusOr<TrainConfig> LoadTrainConfig(const std::string& path) {
  ASSIGN_OR_RETURN(YamlDocument doc, YamlDocument::LoadFile(path));
  TrainConfig c;
  YamlSection root = doc.root();
  std::string agent = policy::AgentKindName(c.agent);
  root.Read("agent", &agent);
  root.Read("train_cycle", &c.train_cycle);
  root.Read("eval_cycle", &c.eval_cycle);
  root.Read("train_noise", &c.train_noise);
  root.Read("cycles", &c.cycles);
  root.Read("learn_every_steps", &c.learn_every_steps);
  root.Read("updates_per_learn", &c.updates_per_learn);
  root.Read("batch_transitions", &c.batch_transitions);
  root.Read("sequence_length", &c.sequence_length);
  int replay_max = static_cast<int>(c.replay_max_sequences);
  int replay_min = static_cast<int>(c.min_replay_sequences);
  root.Read("replay_max_sequences", &replay_max);
  root.Read("min_replay_sequences", &replay_min);
  c.replay_max_sequences = replay_max;
  c.min_replay_sequences = replay_min;
  absl::Status gate = ReadGateOptions(root, &c.gate);
  root.Read("train_vehicles", &c.train_vehicles);
  root.Read("checkpoint_every", &c.checkpoint_every);
  root.Read("final_eval_runs", &c.final_eval_runs);
  root.Read("eval_runs", &c.eval_runs);
  root.Read("final_eval_cycles", &c.final_eval_cycles);
  root.Read("select_max_accel_rmse", &c.select_max_accel_rmse);
  root.Read("select_max_shift_ratio", &c.select_max_shift_ratio);
  root.Read("publish_every_updates", &c.publish_every_updates);
  root.Read("seed", &c.seed);
  fleet_sim::ReadSimConfig(root.Section("sim"), &c.sim);

  ReadControllerConfig(root.Section("controller"), &c.controller);
  ReadMpoConfig(root.Section("mpo"), &c.mpo);
  RETURN_IF_ERROR(doc.Finish());
  if (!gate.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", gate.message()));
  auto kind = policy::ParseAgentKind(agent);
  if (!kind.ok())
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", kind.status().message()));
  c.agent = *kind;
  c.mpo.seed = c.seed;
  absl::Status valid = c.Validate();
  if (!valid.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", valid.message()));
  return c;
}

}  // namespace rpl::learner
