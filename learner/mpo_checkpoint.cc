// MpoLearner's checkpoint: Save() and Restore() (the format is in mpo_learner.h).

#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "common/atomic_file.h"
#include "common/status_macros.h"
#include "learner/mpo_learner.h"
#include "policy/weights.h"

namespace rpl::learner {
namespace {

constexpr char kStateMagic[4] = {'R', 'P', 'L', 'S'};
constexpr uint32_t kStateVersion = 2;  // 2: the critic's error average

template <typename T>
void Put(std::string* out, const T& v) {
  out->append(reinterpret_cast<const char*>(&v), sizeof(T));
}

template <typename Scalar>
void PutAdam(std::string* out, const AdamStateT<Scalar>& s) {
  Put<int64_t>(out, s.step);
  Put<uint64_t>(out, s.m.size());
  out->append(reinterpret_cast<const char*>(s.m.data()), s.m.size() * sizeof(Scalar));
  out->append(reinterpret_cast<const char*>(s.v.data()), s.v.size() * sizeof(Scalar));
}

class Reader {
 public:
  Reader(const std::string& bytes, std::string name) : b_(bytes), name_(std::move(name)) {}
  template <typename T>
  absl::Status Get(T* v) {
    if (pos_ + sizeof(T) > b_.size()) return Truncated();
    std::memcpy(v, b_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return absl::OkStatus();
  }
  template <typename Scalar>
  absl::Status GetAdam(AdamStateT<Scalar>* s, uint64_t expected_size) {
    uint64_t n;
    RETURN_IF_ERROR(Get(&s->step));
    RETURN_IF_ERROR(Get(&n));
    if (n != expected_size) {
      return absl::InvalidArgumentError(absl::StrCat(name_, ": optimiser state has ", n,
                                                     " parameters, this learner ", expected_size));
    }
    if (pos_ + 2 * n * sizeof(Scalar) > b_.size()) return Truncated();
    s->m.resize(n);
    s->v.resize(n);
    std::memcpy(s->m.data(), b_.data() + pos_, n * sizeof(Scalar));
    pos_ += n * sizeof(Scalar);
    std::memcpy(s->v.data(), b_.data() + pos_, n * sizeof(Scalar));
    pos_ += n * sizeof(Scalar);
    return absl::OkStatus();
  }
  size_t pos() const { return pos_; }

 private:
  absl::Status Truncated() const {
    return absl::InvalidArgumentError(absl::StrCat(name_, ": truncated at byte ", pos_));
  }
  const std::string& b_;
  std::string name_;
  size_t pos_ = 0;
};

}  // namespace

absl::Status MpoLearner::Save(const std::string& dir) const {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return absl::InternalError(absl::StrCat(dir, ": cannot create: ", ec.message()));
  policy::WeightSet ws;
  ws.version = static_cast<uint64_t>(updates_);
  ws.metadata["obs_size"] = std::to_string(layout_.obs_size);
  ws.networks["actor"] = actor_;
  ws.networks["critic"] = critic_;
  ws.networks["target_actor"] = target_actor_;
  ws.networks["target_critic"] = target_critic_;
  if (config_.num_critics == 2) {
    ws.metadata["num_critics"] = std::to_string(config_.num_critics);
    ws.networks["critic2"] = critic2_;
    ws.networks["target_critic2"] = target_critic2_;
  }
  RETURN_IF_ERROR(policy::SaveWeights(dir + "/networks.rplw", ws));

  std::string state(kStateMagic, 4);
  Put<uint32_t>(&state, kStateVersion);
  Put<int64_t>(&state, updates_);
  Put<double>(&state, critic_mse_ema_);
  Put<uint64_t>(&state, rng_.state());
  for (double d : dual_raw_) Put<double>(&state, d);
  PutAdam(&state, actor_opt_->ExportState());
  PutAdam(&state, critic_opt_->ExportState());
  PutAdam(&state, dual_opt_->ExportState());
  if (config_.num_critics == 2) PutAdam(&state, critic2_opt_->ExportState());
  Put<uint64_t>(&state, policy::Fnv1a64(state));
  return WriteFileAtomically(dir + "/learner_state.bin", state);
}

absl::Status MpoLearner::Restore(const std::string& dir) {
  ASSIGN_OR_RETURN(policy::WeightSet ws, policy::LoadWeights(dir + "/networks.rplw"));
  if (auto it = ws.metadata.find("obs_size");
      it != ws.metadata.end() && it->second != std::to_string(layout_.obs_size)) {
    // Another agent kind or sim.observation than the checkpoint's.
    return absl::InvalidArgumentError(
        absl::StrCat(dir, "/networks.rplw: the checkpoint's networks read ", it->second,
                     "-float observations, this learner's ", layout_.obs_size,
                     " (another agent or sim.observation than the checkpoint's)"));
  }
  {
    auto it = ws.metadata.find("num_critics");
    const std::string stored = it == ws.metadata.end() ? "1" : it->second;
    if (stored != std::to_string(config_.num_critics)) {
      return absl::InvalidArgumentError(
          absl::StrCat(dir, "/networks.rplw: the checkpoint has ", stored,
                       " critic(s), this learner's mpo.num_critics is ", config_.num_critics));
    }
  }
  policy::Mlp actor = actor_, critic = critic_, ta = target_actor_, tc = target_critic_;
  policy::Mlp critic2 = critic2_, tc2 = target_critic2_;
  RETURN_IF_ERROR(policy::AssignNetwork(ws, "actor", &actor));
  RETURN_IF_ERROR(policy::AssignNetwork(ws, "critic", &critic));
  RETURN_IF_ERROR(policy::AssignNetwork(ws, "target_actor", &ta));
  RETURN_IF_ERROR(policy::AssignNetwork(ws, "target_critic", &tc));
  if (config_.num_critics == 2) {
    RETURN_IF_ERROR(policy::AssignNetwork(ws, "critic2", &critic2));
    RETURN_IF_ERROR(policy::AssignNetwork(ws, "target_critic2", &tc2));
  }

  const std::string path = dir + "/learner_state.bin";
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open"));
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string bytes = ss.str();
  if (bytes.size() < 4 + 8 || std::memcmp(bytes.data(), kStateMagic, 4) != 0) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not an rpl learner state file"));
  }
  uint64_t stored;
  std::memcpy(&stored, bytes.data() + bytes.size() - 8, 8);
  if (stored != policy::Fnv1a64(absl::string_view(bytes.data(), bytes.size() - 8))) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": checksum mismatch (corrupt file)"));
  }
  Reader r(bytes, path);
  char magic[4];
  for (char& ch : magic) RETURN_IF_ERROR(r.Get(&ch));
  uint32_t version;
  RETURN_IF_ERROR(r.Get(&version));
  if (version != kStateVersion && version != 1) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": unsupported learner state version ", version));
  }
  int64_t updates;
  uint64_t rng_state;
  std::vector<double> duals(4);
  RETURN_IF_ERROR(r.Get(&updates));
  double critic_mse_ema = -1.0;  // version 1 files: the average starts afresh
  if (version >= 2) RETURN_IF_ERROR(r.Get(&critic_mse_ema));
  if (!std::isfinite(critic_mse_ema)) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": critic error average is not finite"));
  }
  RETURN_IF_ERROR(r.Get(&rng_state));
  for (double& d : duals) RETURN_IF_ERROR(r.Get(&d));
  if (updates < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": update count ", updates, " has to be >= 0"));
  }
  for (size_t k = 0; k < duals.size(); ++k) {
    if (!std::isfinite(duals[k])) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": dual variable ", k, " is not finite (", duals[k], ")"));
    }
  }
  AdamState a_state, c_state, c2_state;
  AdamStateT<double> d_state;
  RETURN_IF_ERROR(r.GetAdam(&a_state, actor.num_parameters()));
  RETURN_IF_ERROR(r.GetAdam(&c_state, critic.num_parameters()));
  RETURN_IF_ERROR(r.GetAdam(&d_state, 4));
  if (config_.num_critics == 2) RETURN_IF_ERROR(r.GetAdam(&c2_state, critic2.num_parameters()));
  if (r.pos() + 8 != bytes.size()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": unexpected trailing bytes"));
  }
  Adam a_opt = *actor_opt_, c_opt = *critic_opt_;
  AdamT<double> d_opt = *dual_opt_;
  RETURN_IF_ERROR(a_opt.ImportState(std::move(a_state)));
  RETURN_IF_ERROR(c_opt.ImportState(std::move(c_state)));
  RETURN_IF_ERROR(d_opt.ImportState(std::move(d_state)));
  std::optional<Adam> c2_opt = critic2_opt_;
  if (config_.num_critics == 2) RETURN_IF_ERROR(c2_opt->ImportState(std::move(c2_state)));
  // Everything checked: commit.
  actor_ = std::move(actor);
  critic_ = std::move(critic);
  target_actor_ = std::move(ta);
  target_critic_ = std::move(tc);
  critic2_ = std::move(critic2);
  target_critic2_ = std::move(tc2);
  critic2_opt_ = std::move(c2_opt);
  actor_opt_ = std::move(a_opt);
  critic_opt_ = std::move(c_opt);
  dual_opt_ = std::move(d_opt);
  dual_raw_ = duals;
  rng_.set_state(rng_state);
  updates_ = updates;
  critic_mse_ema_ = critic_mse_ema;
  return absl::OkStatus();
}

}  // namespace rpl::learner
