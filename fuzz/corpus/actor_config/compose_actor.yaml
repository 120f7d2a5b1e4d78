# rpl-actor in the compose fleet (deploy/docker-compose.yml, `--scale rpl-actor=N`) and the
# Kubernetes Deployment (deploy/k8s/): every key as in deploy/config/actor.yaml.

# auto: this container's (pod's) host name, so that every replica is its own vehicle group
# (vehicles "<host>-v0" ...). Names longer than 40 bytes are shortened with a hash.
actor_id: auto
vehicles: 4
agent: rpl
# The learner's PolicyService by its compose service name (a Kubernetes Service of the same name).
policy_address: rpl-learner:50052
# Fixed port inside the container: Prometheus metrics 9464.
metrics_address: 0.0.0.0:9464

dds:
  domain_id: 0               # the replay service's domain
  topic: rpl_experience
  telemetry_topic: rpl_telemetry

chunk_steps: 25
routes: [ftp75+hudds]
noise: true
eval_every_episodes: 2       # every other drive: the policy's mode on the noise-free route
max_episodes: 0              # until stopped
realtime_factor: 0           # as fast as the CPU allows; 1 = real time
seed: 1                      # with actor_id: each replica draws its own vehicles and noise

sim:
  dt_s: 0.2
  fleet:
    mass_kg: [8000, 14000]
    rolling_resistance: [0.012, 0.018]
    drag_coefficient: [0.7, 0.9]
