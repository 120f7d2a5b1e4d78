# rpl-actor --config deploy/config/actor.yaml: a group of simulated trucks (one batched fleet
# in one process) driving on the source policy plus the residual policy the learner publishes,
# writing their experience to the replay service over DDS. Every key is optional; the values
# below are the defaults except policy_address and sim.fleet. Unknown keys are rejected.

# Names this actor (1..58 bytes of letters, digits, _ . -). Vehicle i is "<actor_id>-v<i>":
# the key of its experience chunks, telemetry and metrics. Unique across the fleet. `auto`: this
# host's name (a container's or pod's, at most 40 bytes), so that replicas name themselves;
# `rpl-actor --actor-id ID` overrides it.
actor_id: a0
# Trucks in this process, 1..1024, stepped together as one batched Fleet; their residual comes
# from one forward pass of the policy network per step.
vehicles: 4
# rpl (residual on the source policy) or rl (from scratch). Must match the published policies:
# a version of the other kind is rejected (counted in rpl_actor_policy_rejects_total).
agent: rpl
# RPL: the gear head (prior | summed) that steps driven before the first policy are recorded
# under; it must match the learner's mpo.gear_residual (a running policy uses its own).
gear_residual: prior
# The learner's PolicyService, host:port (`rpl train --serve`). Watched for new versions,
# reconnecting with backoff while it is down. Empty: drive the source policy only.
policy_address: 127.0.0.1:50051
# Non-volatile state (actor/policy_state.h): the directory (created when missing; relative to
# this file's directory) where the last policy version applied is recorded, right after it is
# applied, as the file applied_policy.state (the version's number and sha256, and the message
# as received, signature included), replaced atomically (temporary file, fsync, rename, fsync
# of the directory: a kill -9 or a power cut leaves the old record or the new one). At start
# the record is verified exactly as a downloaded version (signature under policy_public_keys,
# sha256, shape, finiteness, agent kind, gearbox, safety.max_policy_age_s) and, if good, driven
# from the first step ("restored policy version N from FILE", rpl_actor_policy_restored_version);
# the learner's versions older than it are refused (older_version), the same number with other
# bytes too (version_conflict), so neither a learner restarted without its checkpoint nor a
# replayed old signed version moves the vehicles back. A damaged record or one that fails
# verification is counted in rpl_actor_policy_rejects_total (stored_state, or the check's
# reason, e.g. bad_signature), logged with the file and what is wrong, and the vehicles start
# on the source policy; while the record's header is intact its version number still bounds
# what is accepted. One directory per actor process (with `actor_id: auto` replicas: one
# volume each). To start over (e.g. a new learner numbering from 1), remove the file. Empty: no
# state, a restarted actor starts on the source policy and accepts what the learner serves.
# `rpl-actor --state-dir DIR` overrides it; `rpl fleet up` sets OUT/actors/<actor id>.
state_dir: ""
# The Prometheus endpoint (http://HOST:PORT/metrics), host:port; port 0 picks a free port.
# The bound address is printed on stdout as "metrics on 127.0.0.1:PORT".
metrics_address: 127.0.0.1:0
# Public keys (PEM files; `rpl keygen` writes policy_signing_key.pub.pem) whose Ed25519
# signatures on published versions this actor trusts (docs/security.md). A version signed by
# another key, or whose signature does not verify, is rejected. Empty: signatures unchecked.
policy_public_keys: []
# Reject unsigned versions: true, false, or auto (true exactly when policy_public_keys is set).
# true without keys is an error.
require_signed: auto

# The safety envelope every command passes before it reaches the truck (whatever the weights
# or a policy's controller scales say), counted in rpl_actor_safety_clamps_total{bound}.
safety:
  # Largest residual |applied torque - source torque| at the wheels, N*m, > 0 (RPL agent).
  max_residual_torque_nm: 5000
  # Bounds of the applied wheel torque, N*m (min < max). Gear changes are always held to one
  # step and to gears 1..N.
  min_torque_nm: -60000
  max_torque_nm: 60000
  # A policy created more than this many seconds ago is not applied, and one acting that gets
  # this old is dropped for the source policy (rpl_actor_policy_fallback 1, the vehicles'
  # rpl_vehicle_policy_version 0) until a fresh version arrives. 0: no limit.
  max_policy_age_s: 0
  # The driver's braking floor: while A_des is below this (m/s^2, < 0) or the time to
  # collision is under driver_ttc_limit_s (s; 0: never), the source's torque caps the command.
  driver_brake_threshold_mps2: -1.0
  driver_ttc_limit_s: 4.0

# Transport security (docs/security.md, "Transport security"). Paths relative to this file's
# directory. Without a tls section gRPC is plaintext and a warning is printed at start;
# `tls: {insecure: true}` asks for plaintext deliberately. `rpl certs` makes dev-mode files.
# tls:
#   ca: certs/ca.crt        # the fleet CA certificate(s), PEM: verifies the peer
#   cert: certs/actor-a0.crt   # this process's certificate, PEM (client certificate with the URI SAN
#                           # spiffe://rpl/<fleet>/actor/<actor_id>)
#   key: certs/actor-a0.key    # its private key, PEM (unencrypted; keep it 0600)
#   server_name: rpl-learner  # the name the learner's certificate must carry, when it is not
#                             # the host of policy_address

dds:
  # DDS domain of the fleet, 0..230 (the replay service's domain).
  domain_id: 0
  # Topic of the ExperienceChunk samples (proto/dds/experience.idl); the replay service's topic.
  topic: rpl_experience
  # Topic of the VehicleTelemetry samples, one per vehicle per finished episode.
  telemetry_topic: rpl_telemetry

# Steps per experience chunk, 1..4096 (25 steps are 5 s of driving at 0.2 s a step). A chunk
# also ends at an episode's end and when the policy version changes.
chunk_steps: 25
# Resend buffer (docs/reliability.md): experience steps written but not yet acknowledged durable
# by the replay service (topic rpl_experience_ack) are kept, and written again when a replay
# reader matches anew (the service restarted, the network healed); when acks stall for
# resend_stall_s seconds (> 0), each vehicle's oldest unacknowledged chunk is written again. When the buffer holds resend_buffer_steps steps the vehicles
# wait (back-pressure, counted in rpl_actor_experience_backpressure_waits_total): nothing is
# dropped (rpl_actor_experience_dropped_steps_total stays 0). 0: no buffer, no acks awaited (a
# replay restart or a network cut longer than the DDS lease loses what was in flight). 0 or >=
# chunk_steps; about 100 bytes a step. Metrics: rpl_actor_resend_buffer_steps (fill),
# rpl_actor_experience_resent_steps_total.
resend_buffer_steps: 50000
resend_stall_s: 3
# At the end of a run (max_episodes reached), how long (s, >= 0) to wait for the last acks,
# resending as needed, before exiting.
final_ack_timeout_s: 30
# Routes: cycle specs as `rpl eval --cycle` takes them (a shipped name, see `rpl inspect
# cycles`; a CSV path time_s,speed_mps; several joined by '+'). Vehicle i drives
# routes[i % number of routes]; one route is one episode.
routes: [ftp75+hudds]
# Lead-vehicle speed noise on training drives (sim.lead sets its amplitude and window).
# Evaluation drives are always noise-free.
noise: true
# Every k-th episode of a vehicle (episodes k-1, 2k-1, ...) is an evaluation drive: the
# policy's mode, no noise, no experience written. 0: never.
eval_every_episodes: 5
# Episodes per vehicle (training and evaluation together); when every vehicle has driven them
# the actor flushes its experience and exits 0. 0: drive until SIGINT / SIGTERM.
max_episodes: 0
# Pacing: 0 as fast as possible, 1 real time (sim.dt_s of wall time per step), N: N times
# real time. >= 0.
realtime_factor: 0
# Vehicle i's lead-noise seeds, vehicle parameters (drawn within sim.fleet) and action
# sampling derive from (seed, actor_id, i): reruns are reproducible.
seed: 1

# The simulated truck: fleet_sim's SimConfig, as in deploy/config/sim.yaml (every key there
# may appear here). sim.fleet gives each vehicle its own mass, rolling resistance and drag
# coefficient, drawn uniformly from [min, max]; empty keeps sim.vehicle's value.
# sim.observation (default eco_assist) is the state the vehicles report: the replay service's
# observation has to be the same, and a policy version reading another state is rejected
# (reason observation).
sim:
  dt_s: 0.2
  fleet:
    mass_kg: [8000, 14000]
    rolling_resistance: [0.012, 0.018]
    drag_coefficient: [0.7, 0.9]
