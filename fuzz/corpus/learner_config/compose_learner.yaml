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
