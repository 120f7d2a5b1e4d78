#!/usr/bin/python3
"""The MPO + Retrace update of learner/mpo_learner.cc, written in PyTorch (float32).

A reference for `rpl bench learner`: the same shapes and the same work per update as
MpoLearner::Update(), so that the two can be timed side by side with the same thread count.
It is written for clarity, in idiomatic PyTorch, not tuned beyond that.

Shapes as `rpl train` draws a batch (learner/train.cc): --batch-transitions transitions as
B = ceil(batch_transitions / T) sequences of L = T + 1 steps (3072 -> 205 sequences of 16 steps,
N = B * L = 3280 states).

One update (the bias-free gear head, mpo.gear_residual: prior, the default):
  1. Target actor at all N states, the source prior kappa added to the logit of the source's
     gear change (state row 5); M torques sampled per state; the target critic, which values
     the three gears at once (input: state and torque; output: Q per gear), on all N * M
     samples, in column blocks like the C++ learner.
  2. Critic: Retrace targets on the T transitions of each sequence, with V the exact
     expectation over the gears of the sampled Q and truncated importance weights
     c = lambda * min(1, pi / mu); squared loss at the replayed gear; Adam with clipping.
  3. E-step on the first T states: torque weights softmax(Q_marginal / eta) with the
     temperature dual; the gear distribution q ~ p0 exp(Qbar / gear_temperature) (p0 the fixed
     source prior, Qbar the gears' values averaged over the torque samples).
  4. M-step: decoupled weighted maximum likelihood (mean fitted with the target's std, std
     with the target's mean) and the gear cross-entropy to q, plus alpha * KL terms; Adam on
     the actor with clipping.
  5. Dual Adam step on the softplus-parameterised eta, alpha_mean, alpha_std, alpha_gear, then
     their floors.
  6. Every 100 updates the target networks copy the online ones.

Also timed, alone: the target critic on batch_transitions * M (state, sampled action) rows
(3072 x 40), in the same blocks ("estep_critic_forward_ms").

Prints one JSON line on stdout:
  {"updates_per_s", "ms_per_update", "estep_critic_forward_ms", "threads", "torch_version",
   "blas", "blas_library", ...}
or, when torch cannot be imported, {"error": "...", "missing": "torch"} and exits with status 2.

torch's matrix products run in the BLAS it was linked against; Debian's python3-torch takes the
system's libblas.so.3, which is the slow reference (netlib) implementation unless an optimised
one is installed (apt-get install libopenblas0-pthread). "blas" says which one was loaded.

Run with Debian's interpreter (python3-torch is a Debian package):
  /usr/bin/python3 bench/pytorch_mpo_reference.py --threads 1
"""

import argparse
import json
import math
import os
import sys
import time


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch-transitions", type=int, default=3072,
                   help="transitions per update, drawn as sequences of sequence-length - 1")
    p.add_argument("--sequence-length", type=int, default=16, help="L = T + 1 steps")
    p.add_argument("--num-samples", type=int, default=40, help="M actions per state")
    p.add_argument("--obs-size", type=int, default=6, help="observation size (RPL agent: 6)")
    p.add_argument("--hidden", default="256,256,256", help="hidden sizes, comma-separated")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    p.add_argument("--critic-block", type=int, default=1024,
                   help="columns per target-critic block (MpoConfig::critic_block_columns)")
    p.add_argument("--warmup", type=int, default=1, help="untimed updates first")
    p.add_argument("--iterations", type=int, default=0,
                   help="timed updates; 0: as many as fit in --min-time (at least 1)")
    p.add_argument("--min-time", type=float, default=2.0, help="seconds, when --iterations 0")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    if args.sequence_length < 2 or args.batch_transitions < 1 or args.num_samples < 1:
        p.error("need --sequence-length >= 2, --batch-transitions >= 1, --num-samples >= 1")
    return args


ARGS = parse_args()
# Thread counts must be fixed before torch (and its OpenMP / OpenBLAS) is loaded.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = str(ARGS.threads)

try:
    import torch
    import torch.nn.functional as F
except ImportError as e:  # python3-torch not installed: say so, the C++ side reports it
    print(json.dumps({"error": f"cannot import torch with {sys.executable}: {e} "
                               "(apt-get install python3-torch libopenblas0-pthread)",
                      "missing": "torch"}))
    sys.exit(2)

# Hyperparameters: MpoConfig's defaults (learner/mpo_learner.h).
ACTOR_LR, CRITIC_LR, DUAL_LR = 5e-5, 1e-4, 1e-2
DISCOUNT, RETRACE_LAMBDA = 0.99, 0.9
EPSILON, EPSILON_MEAN, EPSILON_STD, EPSILON_GEAR = 0.1, 0.1, 0.001, 0.1
INITIAL_DUALS = (1.0, 1.0, 10.0, 1.0)  # eta, alpha_mean, alpha_std, alpha_gear
MIN_DUAL = 1e-8
MIN_TEMPERATURE, MIN_ALPHA = 1e-3, 1e-3
GEAR_TEMPERATURE, SOURCE_GEAR_LOGIT = 0.1, 3.0
SOURCE_GEAR_ROW = 5  # policy::kSourceGearChangeRow
TARGET_UPDATE_PERIOD = 100
MAX_GRAD_NORM = 40.0
MIN_STD, MAX_STD = 0.01, 1.0  # HybridPolicyOptions
INITIAL_STD, INITIAL_KEEP_GEAR_LOGIT = 0.2, 2.0
NUM_GEARS = 3  # gear change -1, 0, +1 as index 0, 1, 2
HEAD_SIZE = 2 + NUM_GEARS  # raw mean, raw std, gear logits


def mlp(sizes):
    """Linear layers with ReLU between them; the last layer is linear."""
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(torch.nn.ReLU())
    return torch.nn.Sequential(*layers)


def make_actor(obs_size, hidden):
    """The residual (RPL) actor: zero last layer, biases set where exploration starts."""
    net = mlp([obs_size, *hidden, HEAD_SIZE])
    last = net[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
        s = (INITIAL_STD - MIN_STD) / (MAX_STD - MIN_STD)
        last.bias[1] = math.log(s / (1 - s))
        # The bias-free head starts from the source prior alone (no keep-gear bias).
    return net


def source_onehot(obs):
    """One-hot (..., 3) of the source's gear change in the state's row 5."""
    return F.one_hot(obs[..., SOURCE_GEAR_ROW].round().clamp(-1, 1).long() + 1, NUM_GEARS).to(obs.dtype)


def policy_head(raw, obs):
    """Network output (..., 5) -> (mean, std, gear log-probs), the source prior in the logits."""
    mean = torch.tanh(raw[..., 0])
    std = MIN_STD + (MAX_STD - MIN_STD) * torch.sigmoid(raw[..., 1])
    log_probs = F.log_softmax(raw[..., 2:] + SOURCE_GEAR_LOGIT * source_onehot(obs), dim=-1)
    return mean, std, log_probs


def normal_log_prob(x, mean, std):
    return -0.5 * ((x - mean) / std) ** 2 - torch.log(std) - 0.5 * math.log(2 * math.pi)


def critic_input(obs, torque):
    """Critic input rows: observation, clipped torque (the output is Q per gear)."""
    return torch.cat([obs, torque.clamp(-1.0, 1.0).unsqueeze(-1)], dim=-1)


def critic_in_blocks(net, x, block):
    """Q per gear of `net` for every row of x (K x inputs -> K x 3), block rows at a time."""
    return torch.cat([net(x[k:k + block]) for k in range(0, x.shape[0], block)])


def retrace_targets(q_t, v_t, r, d, log_rho, lam):
    """Retrace targets G (B x T), as learner/retrace.h:
         G_{T-1} = r_{T-1} + d_{T-1} V_T
         G_i     = r_i + d_i (V_{i+1} + c_{i+1} (G_{i+1} - Q_{i+1})),  i = T-2 .. 0
       with c_j = lambda * min(1, exp(log_rho_j)). Column k of q_t, v_t, log_rho is step k+1."""
    t_len = r.shape[1]
    c = lam * torch.exp(torch.clamp(log_rho, max=0.0))
    g = [None] * t_len
    g[t_len - 1] = r[:, t_len - 1] + d[:, t_len - 1] * v_t[:, t_len - 1]
    for i in range(t_len - 2, -1, -1):
        g[i] = r[:, i] + d[:, i] * (v_t[:, i] + c[:, i] * (g[i + 1] - q_t[:, i]))
    return torch.stack(g, dim=1)


class Mpo:
    def __init__(self, obs_size, hidden, num_samples, critic_block):
        self.m = num_samples
        self.block = critic_block
        self.actor = make_actor(obs_size, hidden)
        self.critic = mlp([obs_size + 1, *hidden, NUM_GEARS])
        self.target_actor = make_actor(obs_size, hidden)
        self.target_critic = mlp([obs_size + 1, *hidden, NUM_GEARS])
        self.target_actor.load_state_dict(self.actor.state_dict())
        self.target_critic.load_state_dict(self.critic.state_dict())
        for p in [*self.target_actor.parameters(), *self.target_critic.parameters()]:
            p.requires_grad_(False)
        # Raw (pre-softplus) duals: eta, alpha_mean, alpha_std, alpha_gear.
        inv_softplus = [math.log(math.expm1(v)) for v in INITIAL_DUALS]
        self.dual_raw = torch.tensor(inv_softplus, requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=ACTOR_LR)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=CRITIC_LR)
        self.dual_opt = torch.optim.Adam([self.dual_raw], lr=DUAL_LR)
        self.updates = 0

    def update(self, batch):
        obs, torque, gear = batch["obs"], batch["torque"], batch["gear"]  # B x L (x obs)
        reward, discount, mu_logp = batch["reward"], batch["discount"], batch["log_prob"]
        b, length, obs_size = obs.shape
        t_len, m = length - 1, self.m

        # 1. Target policy, M samples per state, the target critic on all B * L * M samples.
        with torch.no_grad():
            t_mean, t_std, t_logp = policy_head(self.target_actor(obs), obs)  # B x L (x 3)
            t_p = t_logp.exp()
            s_torque = t_mean.unsqueeze(-1) + t_std.unsqueeze(-1) * torch.randn(b, length, m)
            x = critic_input(obs.unsqueeze(2).expand(b, length, m, obs_size), s_torque)
            q_samples = critic_in_blocks(self.target_critic, x.reshape(-1, x.shape[-1]),
                                         self.block).reshape(b, length, m, NUM_GEARS)
            q_marginal = (q_samples * t_p.unsqueeze(2)).sum(-1)  # B x L x M

            # 2a. Retrace targets on the T transitions.
            v_t = q_marginal[:, 1:].mean(dim=-1)  # V at steps 1..T
            pi_logp = (normal_log_prob(torque, t_mean, t_std)
                       + t_logp.gather(-1, gear.unsqueeze(-1)).squeeze(-1))
            log_rho = (pi_logp - mu_logp)[:, 1:t_len]  # steps 1..T-1
            x_next = critic_input(obs[:, 1:t_len], torque[:, 1:t_len])
            q_t = self.target_critic(x_next).gather(-1, gear[:, 1:t_len].unsqueeze(-1)).squeeze(-1)
            targets = retrace_targets(q_t, v_t, reward[:, :t_len], discount[:, :t_len],
                                      log_rho, RETRACE_LAMBDA)

        # 2b. Critic step on the replayed actions of steps 0..T-1.
        x_rep = critic_input(obs[:, :t_len], torque[:, :t_len])
        q_online = self.critic(x_rep).gather(-1, gear[:, :t_len].unsqueeze(-1)).squeeze(-1)
        critic_loss = 0.5 * ((q_online - targets) ** 2).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.critic.parameters(), MAX_GRAD_NORM)
        self.critic_opt.step()

        # 3. E-step on the first T states: weights and the temperature dual
        #    g(eta) = eta * epsilon + eta * mean(logsumexp(Q / eta) - log M).
        duals = F.softplus(self.dual_raw) + MIN_DUAL
        eta, alpha_mean, alpha_std, alpha_gear = duals[0], duals[1], duals[2], duals[3]
        q_e = q_marginal[:, :t_len].reshape(-1, m)  # (B T) x M
        weights = F.softmax(q_e / eta.detach(), dim=-1)
        eta_loss = eta * EPSILON + eta * (torch.logsumexp(q_e / eta, dim=-1)
                                          - math.log(m)).mean()
        with torch.no_grad():
            q_bar = q_samples[:, :t_len].mean(dim=2).reshape(-1, NUM_GEARS)
            log_p0 = SOURCE_GEAR_LOGIT * source_onehot(obs[:, :t_len]).reshape(-1, NUM_GEARS)
            gear_q = F.softmax(log_p0 + q_bar / GEAR_TEMPERATURE, dim=-1)

        # 4. M-step: decoupled weighted maximum likelihood with KL(target || online) terms.
        tm = t_mean[:, :t_len].reshape(-1, 1)
        ts = t_std[:, :t_len].reshape(-1, 1)
        tlp = t_logp[:, :t_len].reshape(-1, NUM_GEARS)
        a_torque = s_torque[:, :t_len].reshape(-1, m)
        obs_e = obs[:, :t_len].reshape(-1, obs_size)
        o_mean, o_std, o_logp = policy_head(self.actor(obs_e), obs_e)
        o_mean, o_std = o_mean.unsqueeze(-1), o_std.unsqueeze(-1)
        nll = (-(weights * (normal_log_prob(a_torque, o_mean, ts)       # mean, target std
                            + normal_log_prob(a_torque, tm, o_std))).sum(-1).mean()  # std
               - (gear_q * o_logp).sum(-1).mean())                      # categorical
        kl_mean = ((o_mean - tm) ** 2 / (2 * ts ** 2)).mean()
        kl_std = (torch.log(o_std / ts) + ts ** 2 / (2 * o_std ** 2) - 0.5).mean()
        kl_gear = (tlp.exp() * (tlp - o_logp)).sum(-1).mean()
        actor_loss = (nll + alpha_mean.detach() * kl_mean + alpha_std.detach() * kl_std
                      + alpha_gear.detach() * kl_gear)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.actor.parameters(), MAX_GRAD_NORM)
        self.actor_opt.step()

        # 5. Duals: the temperature's loss and alpha * (epsilon - KL) with the KLs held fixed.
        dual_loss = (eta_loss
                     + alpha_mean * (EPSILON_MEAN - kl_mean.detach())
                     + alpha_std * (EPSILON_STD - kl_std.detach())
                     + alpha_gear * (EPSILON_GEAR - kl_gear.detach()))
        self.dual_opt.zero_grad(set_to_none=True)
        dual_loss.backward()
        self.dual_opt.step()
        with torch.no_grad():  # the floors
            floors = torch.tensor([math.log(math.expm1(MIN_TEMPERATURE))]
                                  + [math.log(math.expm1(MIN_ALPHA))] * 3)
            self.dual_raw.copy_(torch.maximum(self.dual_raw, floors))

        # 6. Target networks.
        self.updates += 1
        if self.updates % TARGET_UPDATE_PERIOD == 0:
            self.target_actor.load_state_dict(self.actor.state_dict())
            self.target_critic.load_state_dict(self.critic.state_dict())
        return critic_loss.item()

    def critic_forward(self, batch):
        """The target critic alone on batch_transitions * M samples (estep_critic_forward_ms)."""
        x = batch["critic_x"]
        with torch.no_grad():
            return critic_in_blocks(self.target_critic, x, self.block)


def synthetic_batch(mpo, sequences, length, obs_size, m, critic_rows):
    """Like bench/learner_bench.cc: uniform observations, actions from the online policy with
    their log-probs as behaviour log-probs, rewards ~ N(-1, 0.5), discount 0.99."""
    obs = torch.rand(sequences, length, obs_size) * 2 - 1
    with torch.no_grad():
        mean, std, logp = policy_head(mpo.actor(obs), obs)
        torque = mean + std * torch.randn(sequences, length)
        gear = torch.distributions.Categorical(logits=logp).sample()
        log_prob = normal_log_prob(torque, mean, std) + logp.gather(-1, gear.unsqueeze(-1))[..., 0]
        s_torque = 0.3 * torch.randn(sequences, length, m)
        critic_x = critic_input(obs.unsqueeze(2).expand(sequences, length, m, obs_size),
                                s_torque).reshape(-1, obs_size + 1)
        critic_x = critic_x[:critic_rows]
    return {"obs": obs, "torque": torque, "gear": gear,
            "reward": -1.0 + 0.5 * torch.randn(sequences, length),
            "discount": torch.full((sequences, length), DISCOUNT), "log_prob": log_prob,
            "critic_x": critic_x.contiguous()}


def blas_in_use():
    """(kind, path) of the BLAS shared object mapped into this process once torch has run a
    matrix product: "openblas", "mkl", "blis", "reference (netlib)" or "unknown"."""
    torch.ones(64, 64) @ torch.ones(64, 64)
    paths = set()
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                path = line.split()[-1] if len(line.split()) >= 6 else ""
                name = os.path.basename(path).lower()
                if "blas" in name or "mkl" in name or "blis" in name:
                    paths.add(os.path.realpath(path))
    except OSError:
        return "unknown", ""
    for kind, key in (("openblas", "openblas"), ("mkl", "mkl"), ("blis", "blis")):
        hits = sorted(p for p in paths if key in os.path.basename(p).lower())
        if hits:
            return kind, hits[0]
    hits = sorted(p for p in paths if os.path.basename(p).startswith("libblas.so"))
    if hits:
        # Debian's libblas3 (the reference implementation) lives in .../blas/; an optimised
        # alternative (OpenBLAS, BLIS, ATLAS) installs its own libblas.so.3 under its own name.
        return ("reference (netlib)" if os.path.basename(os.path.dirname(hits[0])) == "blas"
                else "unknown"), hits[0]
    return "unknown", ""


def timed(fn, warmup, iterations, min_time):
    """Mean seconds per call of fn after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    n, start = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        elapsed = time.perf_counter() - start
        if (iterations > 0 and n >= iterations) or (iterations <= 0 and elapsed >= min_time):
            return elapsed / n, n


def main():
    torch.manual_seed(ARGS.seed)
    torch.set_num_threads(ARGS.threads)
    torch.set_num_interop_threads(1)
    hidden = [int(h) for h in ARGS.hidden.split(",")]
    # As learner/train.cc draws a batch: sequences of sequence_length - 1 transitions.
    sequences = -(-ARGS.batch_transitions // (ARGS.sequence_length - 1))
    estep_rows = ARGS.batch_transitions * ARGS.num_samples
    mpo = Mpo(ARGS.obs_size, hidden, ARGS.num_samples, ARGS.critic_block)
    batch = synthetic_batch(mpo, sequences, ARGS.sequence_length, ARGS.obs_size, ARGS.num_samples,
                            estep_rows)
    blas, blas_library = blas_in_use()

    s_update, n_update = timed(lambda: mpo.update(batch), ARGS.warmup, ARGS.iterations,
                               ARGS.min_time)
    s_critic, n_critic = timed(lambda: mpo.critic_forward(batch), 1, ARGS.iterations,
                               ARGS.min_time)
    print(json.dumps({
        "updates_per_s": 1.0 / s_update,
        "ms_per_update": 1e3 * s_update,
        "update_iterations": n_update,
        "estep_critic_forward_ms": 1e3 * s_critic,
        "estep_critic_forward_iterations": n_critic,
        "estep_critic_samples": int(batch["critic_x"].shape[0]),
        "threads": torch.get_num_threads(),
        "torch_version": torch.__version__,
        "blas": blas,
        "blas_library": blas_library,
        "num_sequences": sequences,
        "sequence_length": ARGS.sequence_length,
        "num_samples": ARGS.num_samples,
        "hidden": hidden,
    }))


if __name__ == "__main__":
    main()
