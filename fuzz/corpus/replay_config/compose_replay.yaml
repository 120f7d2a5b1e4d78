# rpl-replay in the compose fleet (deploy/docker-compose.yml) and the Kubernetes manifests
# (deploy/k8s/): every key as in deploy/config/replay.yaml. Sized like deploy/config/fleet.yaml
# (the same topology as `rpl fleet up`).

# Fixed ports inside the container: gRPC ReplayService 50051, Prometheus metrics 9464.
listen_address: 0.0.0.0:50051
metrics_address: 0.0.0.0:9464

dds:
  domain_id: 0               # the actors' domain; CYCLONEDDS_URI (cyclonedds.xml) is the transport
  topic: rpl_experience
  max_pending_chunks: 1024

agent: rpl
sequence_length: 16          # the learner's sequence_length
discount: 0.95               # the learner's mpo.discount

table:
  max_size: 20000
  seed: 0

rate_limiter:
  min_size_to_sample: 100
  samples_per_insert: 4
  error_buffer: 400

checkpoint:
  # On the rpl-replay-data volume: restored when the container restarts.
  path: /var/lib/rpl/replay/table.ckpt
  period_s: 300
