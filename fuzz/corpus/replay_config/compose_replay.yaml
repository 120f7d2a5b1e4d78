# rpl-replay in the compose fleet (deploy/docker-compose.yml) and the Kubernetes manifests
# (deploy/k8s/): every key as in deploy/config/replay.yaml. Sized like deploy/config/fleet.yaml
# (the same topology as `rpl fleet up`).

# Fixed ports inside the container: gRPC ReplayService 50051, Prometheus metrics 9464.
listen_address: 0.0.0.0:50051
metrics_address: 0.0.0.0:9464

# Mutual TLS: the server certificate, and only clients of the fleet CA (the learner). The
# files are the init service's (compose/pki.sh; in Kubernetes the Secret rpl-tls-servers),
# mounted read-only at /var/lib/rpl/tls.
tls:
  ca: /var/lib/rpl/tls/ca.crt
  cert: /var/lib/rpl/tls/server.crt
  key: /var/lib/rpl/tls/server.key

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

durability:
  # On the rpl-replay-data volume: the write-ahead log and snapshots (docs/reliability.md);
  # a restart, even after kill -9, recovers every acknowledged step.
  dir: /var/lib/rpl/replay/data
  fsync: every_chunk
checkpoint:
  # On the rpl-replay-data volume: restored when the container restarts.
  path: /var/lib/rpl/replay/table.ckpt
  period_s: 300
