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
# The learner's PolicyService, host:port (`rpl train --serve`). Watched for new versions,
# reconnecting with backoff while it is down. Empty: drive the source policy only.
policy_address: 127.0.0.1:50051
# The Prometheus endpoint (http://HOST:PORT/metrics), host:port; port 0 picks a free port.
# The bound address is printed on stdout as "metrics on 127.0.0.1:PORT".
metrics_address: 127.0.0.1:0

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
sim:
  dt_s: 0.2
  fleet:
    mass_kg: [8000, 14000]
    rolling_resistance: [0.012, 0.018]
    drag_coefficient: [0.7, 0.9]
