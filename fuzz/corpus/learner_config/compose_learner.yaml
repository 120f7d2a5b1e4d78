# rpl-learner in the compose fleet (deploy/docker-compose.yml) and the Kubernetes manifests
# (deploy/k8s/): every key as in deploy/config/learner.yaml. Sized like deploy/config/fleet.yaml.

agent: rpl
# The replay service by its compose service name (a Kubernetes Service of the same name).
replay_address: rpl-replay:50051
# Fixed ports inside the container: the PolicyService (the vehicles' endpoint) 50052,
# Prometheus metrics 9464.
listen_address: 0.0.0.0:50052
metrics_address: 0.0.0.0:9464
# On the rpl-learner-data volume: checkpoint/ (restored on restart) and policy_versions/.
out_dir: /var/lib/rpl/learner

# Mutual TLS on both links: the PolicyService presents the server certificate and serves only
# certificates of fleet `rpl` (each actor's for its own vehicles); the replay client presents
# the learner's certificate. The files are the init service's (compose/pki.sh; in Kubernetes
# the Secret rpl-tls-servers), mounted read-only at /var/lib/rpl/tls.
fleet: rpl
tls:
  ca: /var/lib/rpl/tls/ca.crt
  cert: /var/lib/rpl/tls/server.crt
  key: /var/lib/rpl/tls/server.key
  client_cert: /var/lib/rpl/tls/learner.crt
  client_key: /var/lib/rpl/tls/learner.key
# Every published version is signed with this key (`rpl keygen`; mounted into the learner
# only; in Kubernetes copied from the Secret rpl-signing-key with mode 0600).
signing_key_path: /var/lib/rpl/signing/policy_signing_key.pem

batch_transitions: 1024
sequence_length: 16          # the replay service's sequence_length
publish_every_updates: 50
checkpoint_every_updates: 500
max_updates: 0               # until stopped
critic_loss_threshold: 0.1
seed: 1

mpo:
  hidden_sizes: [128, 128]
  num_samples: 20
  discount: 0.95             # the replay service's discount
  epsilon_mean: 0.001
  initial_std: 0.011

sim: {}
