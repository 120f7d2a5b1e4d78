# rpl-learner --config deploy/config/learner.yaml: the learner service (replay service samples
# -> MPO updates with the RPL residual gate, as `rpl train` -> versions served over the gRPC
# PolicyService). Every key but replay_address is optional; the values below are the defaults
# except replay_address. Unknown keys are rejected; errors name the file, line and field.

# The agent: rpl (residual on the source controller, 6 observation floats) or rl (4), 3 more on
# the eco_assist state (sim.observation). Has to match the replay service's agent.
agent: rpl
# Required: the ReplayService (rpl-replay) to sample from, host:port. When it cannot be reached
# or restarts, the learner retries with backoff (100 ms doubling to 5 s) and logs it.
replay_address: 127.0.0.1:50051
# Where the PolicyService is served, host:port; port 0 picks a free port. The bound address is
# printed on stdout as "listening on 127.0.0.1:PORT".
listen_address: 127.0.0.1:0
# The Prometheus endpoint (http://HOST:PORT/metrics), host:port; port 0 picks a free port,
# printed as "metrics on 127.0.0.1:PORT".
metrics_address: 127.0.0.1:0
# Transport security (docs/security.md, "Transport security"). Paths relative to this file's
# directory. Without a tls section gRPC is plaintext and a warning is printed at start;
# `tls: {insecure: true}` asks for plaintext deliberately. `rpl certs` makes dev-mode files.
# tls:
#   ca: certs/ca.crt        # the fleet CA certificate(s), PEM: verifies the peer
#   cert: certs/server.crt   # this process's certificate, PEM (the PolicyService's server certificate)
#   key: certs/server.key    # its private key, PEM (unencrypted; keep it 0600)
#   client_cert: certs/learner.crt  # presented to the replay service; default: cert
#   client_key: certs/learner.key
#   server_name: rpl-replay         # the name the replay's certificate must carry, when it is
#                                   # not the host of replay_address
# The fleet this learner serves; required with tls. Every PolicyService caller's certificate
# must be of this fleet (spiffe://rpl/<fleet>/<role>/<id>), and an actor's certificate covers
# only its own vehicle ids (<id>, <id>-*); other calls end with PERMISSION_DENIED.
# fleet: depot-7

# Holds checkpoint/ (restored on start when present) and policy_versions/ (the published
# versions; numbering continues across restarts).
out_dir: runs/learner
# The Ed25519 private key (PEM, mode 0600) that signs every published version; `rpl keygen
# --out DIR` writes one (DIR/policy_signing_key.pem) and its public half for the vehicles.
# Relative paths are taken from the working directory, as out_dir. Empty (the default):
# versions are published unsigned, and vehicles that require signatures reject them.
signing_key_path: ''

# Transitions per update, >= 1. Drawn as ceil(batch_transitions / (sequence_length - 1))
# sequences of sequence_length steps, as `rpl train` draws them (3072: 205 sequences).
batch_transitions: 3072
# Steps per replayed sequence, >= 2 (the Retrace horizon + 1); has to equal the replay
# service's sequence_length.
sequence_length: 16
# A new policy version every this many updates, >= 1 (and one at start). Each is printed as
# "published version N at update U".
publish_every_updates: 100
# A checkpoint every this many updates, >= 1 (and one on SIGINT / SIGTERM and at max_updates).
checkpoint_every_updates: 1000
# Stop (checkpoint, exit 0) after this many updates in all, counted across restarts; 0: run
# until SIGINT / SIGTERM.
max_updates: 0
# The residual gate (learner/learner_core.h): the RPL residual is applied, and the policy
# trained, once the moving average of the gate's statistic falls below beta, and not before
# gate_min_updates updates; until then the published policy has residual_active false.
# gate_test relative: critic loss / (0.5 variance of its targets), scale-free; absolute: the
# paper's critic loss. beta > 0.
critic_loss_threshold: 0.1
# Weight of the newest update in that moving average, in (0, 1].
critic_loss_ema_rate: 0.05
gate_min_updates: 500
gate_test: relative
# Seed of the networks' initialisation and the learner's sampling.
seed: 1

# The controller the published policies carry, as in deploy/config/train_rpl.yaml.
controller:
  rl_torque_scale_nm: 25000   # wheel torque per unit action, RL agent
  rpl_torque_scale_nm: 5000   # residual wheel torque per unit action, RPL agent
  speed_scale_mps: 30
  accel_scale_mps2: 2
  source_torque_scale_nm: 20000
  decision_steps: 1           # the policy decides every N plant steps and holds (policy/acting.h)

# MPO with a Retrace critic (Table 1), as in deploy/config/train_rpl.yaml. The networks'
# architecture has to match a checkpoint being restored.
mpo:
  hidden_sizes: [256, 256, 256]
  actor_learning_rate: 5.0e-5
  critic_learning_rate: 1.0e-4
  dual_learning_rate: 0.01
  discount: 0.99              # should equal the replay service's discount
  retrace_lambda: 0.9
  num_samples: 40
  epsilon: 0.1
  epsilon_mean: 0.1
  epsilon_std: 0.001
  epsilon_gear: 0.1
  initial_temperature: 1.0
  initial_alpha_mean: 1.0
  initial_alpha_std: 10.0
  initial_alpha_gear: 1.0
  target_update_period: 100
  num_critics: 1              # 2: clipped double Q (the smaller of two target critics)
  reward_center: 0            # subtracted from every reward (e.g. the source's mean, -0.23)
  max_grad_norm: 40
  initial_std: 0.2
  initial_keep_gear_logit: 2.0  # summed head only
  min_std: 0.01
  max_std: 1.0
  gear_residual: prior        # prior (bias-free) | summed; the actors' gear_residual must match
  source_gear_logit: 3.0
  gear_temperature: 0.5       # in critic RMS errors: leaving the source costs kappa x this
  min_gear_temperature_scale: 0.01
  min_temperature: 0.001
  min_alpha: 0.001

# The truck, as in deploy/config/sim.yaml: the learner reads its gearbox for the controller's
# number of gears, and its observation (default eco_assist) for the networks' input size. The
# observation has to be the replay service's and the actors' (a replay service of another
# width refuses the learner's first sample request, which stops the learner naming both).
sim: {}
