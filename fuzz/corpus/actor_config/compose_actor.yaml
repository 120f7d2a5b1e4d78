# rpl-actor in the compose fleet (deploy/docker-compose.yml, services rpl-actor-0, -1, -2) and
# the Kubernetes StatefulSet (deploy/k8s/): every key as in deploy/config/actor.yaml.

# auto: this container's (pod's) host name, rpl-actor-0, rpl-actor-1, ... (the compose
# services' hostname, the Kubernetes StatefulSet's pod names), so that every replica is its own
# vehicle group (vehicles "<host>-v0" ...) with the certificate of that id.
actor_id: auto
vehicles: 4
agent: rpl
# The learner's PolicyService by its compose service name (a Kubernetes Service of the same name).
policy_address: rpl-learner:50052
# Fixed port inside the container: Prometheus metrics 9464.
metrics_address: 0.0.0.0:9464

# Mutual TLS to the learner with this actor's own certificate (spiffe://rpl/rpl/actor/<id>;
# the learner serves it its own vehicles only), and signed versions only: the learner's public
# key (require_signed defaults to true with a key). The init service (compose/pki.sh) gives
# each actor its own directory, mounted read-only at /var/lib/rpl/tls; in Kubernetes an init
# container copies the pod's pair from the Secret rpl-tls-actors.
tls:
  ca: /var/lib/rpl/tls/ca.crt
  cert: /var/lib/rpl/tls/actor.crt
  key: /var/lib/rpl/tls/actor.key
policy_public_keys: [/var/lib/rpl/tls/policy_signing_key.pub.pem]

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
