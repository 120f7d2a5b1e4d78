# rpl-replay --config deploy/config/replay.yaml: the replay service (DDS experience ingest ->
# replay table -> gRPC ReplayService). Every key is optional; the values below are the
# defaults except checkpoint.path. Unknown keys are rejected.

# Where the gRPC server listens, host:port. Port 0 picks a free port; the bound address is
# printed on stdout as "listening on 127.0.0.1:PORT".
listen_address: 127.0.0.1:0
# Prometheus endpoint (http://HOST:PORT/metrics), printed as "metrics on HOST:PORT". Port 0
# picks a free port; empty: none. The series are listed in replay/replay_metrics.h.
metrics_address: 127.0.0.1:0

dds:
  # DDS domain of the fleet's experience stream, 0..230 (the actors' domain).
  domain_id: 0
  # Topic of the ExperienceChunk samples (proto/dds/experience.idl).
  topic: rpl_experience
  # Most chunks the DDS reader holds before the ingest takes them, >= 1. When the table's rate
  # limiter holds inserts back, the reader refuses more, reliable delivery makes the actors
  # resend, and their writes block: back-pressure that paces the vehicles to the learner.
  max_pending_chunks: 1024

# The agent whose experience is stored: rpl (6 observation floats) or rl (4). A row holds the
# observation plus 5 floats (torque, gear, reward, discount, log-probability).
agent: rpl
# Steps per stored sequence, >= 2 (the Retrace horizon + 1). Learners must ask for this length.
sequence_length: 16
# Discount stored in every row (the learner's gamma), in (0, 1].
discount: 0.99

table:
  # Most sequences held; a full table evicts the oldest. >= 1.
  max_size: 1000000
  # Seed of the sampler's random generator.
  seed: 0

rate_limiter:
  # Sampling waits until the table holds this many sequences; 1..table.max_size.
  min_size_to_sample: 1
  # Target sampled sequences per inserted one; 0 (or less): no ratio.
  samples_per_insert: 0
  # Allowed deviation of samples from inserts * samples_per_insert; with a ratio it has to be
  # >= max(1, samples_per_insert).
  error_buffer: 0

checkpoint:
  # The table's checkpoint file (replay/README.md, "Checkpoint format"): restored on start when
  # it exists, written every period_s and on SIGINT / SIGTERM. Empty: no checkpoints.
  path: runs/replay/table.ckpt
  # Seconds between checkpoints, > 0.
  period_s: 300
