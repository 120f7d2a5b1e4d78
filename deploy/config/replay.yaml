# rpl-replay --config deploy/config/replay.yaml: the replay service (DDS experience ingest ->
# replay table -> gRPC ReplayService). Every key is optional; the values below are the
# defaults except checkpoint.path and durability.dir. Unknown keys are rejected.

# Where the gRPC server listens, host:port. Port 0 picks a free port; the bound address is
# printed on stdout as "listening on 127.0.0.1:PORT".
listen_address: 127.0.0.1:0
# Prometheus endpoint (http://HOST:PORT/metrics), printed as "metrics on HOST:PORT". Port 0
# picks a free port; empty: none. The series are listed in replay/replay_metrics.h.
metrics_address: 127.0.0.1:0

# Transport security (docs/security.md, "Transport security"). Paths relative to this file's
# directory. Without a tls section gRPC is plaintext and a warning is printed at start;
# `tls: {insecure: true}` asks for plaintext deliberately. `rpl certs` makes dev-mode files.
# tls:
#   ca: certs/ca.crt        # the fleet CA certificate(s), PEM: verifies the peer
#   cert: certs/server.crt   # this process's certificate, PEM (the ReplayService's server certificate); clients
#                           # (the learner) must present a certificate of tls.ca
#   key: certs/server.key    # its private key, PEM (unencrypted; keep it 0600)

dds:
  # DDS domain of the fleet's experience stream, 0..230 (the actors' domain).
  domain_id: 0
  # Topic of the ExperienceChunk samples (proto/dds/experience.idl).
  topic: rpl_experience
  # Most chunks the DDS reader holds before the ingest takes them, >= 1. When the table's rate
  # limiter holds inserts back, the reader refuses more, reliable delivery makes the actors
  # resend, and their writes block: back-pressure that paces the vehicles to the learner.
  max_pending_chunks: 1024
  # A chunk that starts after a vehicle's next expected step (it overtook the actor's resend of
  # the steps in between, after a reconnect) is held for up to hold_timeout_s seconds (> 0),
  # at most max_held_chunks per vehicle (>= 0; 0: accept the gap at once), waiting for them;
  # then the gap is accepted and its steps counted missing. Keep hold_timeout_s above the
  # actors' resend_stall_s.
  max_held_chunks: 256
  hold_timeout_s: 10

# The agent whose experience is stored: rpl (6 observation floats on the paper state) or rl (4).
# A row holds the observation plus 5 floats (torque, gear, reward, discount, log-probability).
agent: rpl
# The agents' state, as the actors' and the learner's sim.observation: paper, or eco_assist
# (3 floats more: the radar's gap, closing speed and time headway; rpl 9, rl 7). Chunks of
# another observation length are rejected (rpl_replay_rejects_total{reason="observation_size"}),
# and a learner of another width is refused at its first sample request.
observation: eco_assist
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

durability:
  # The replay service's data directory (docs/reliability.md): every accepted chunk is appended
  # to a write-ahead log there (segment files experience-N.log, each record length + CRC-32C
  # framed) before it is acknowledged to the actor (topic rpl_experience_ack); every
  # checkpoint.period_s and on SIGINT / SIGTERM a snapshot (snapshot-N.table + .ingest: the table
  # and the per-vehicle accounting) replaces the segments it covers. On start the newest
  # snapshot is loaded and the log after it replayed (a torn last record is cut off and
  # logged; a corrupt record elsewhere stops the start with an error naming the file and
  # offset, deleting nothing), so even kill -9 loses no acknowledged step. Empty: no log (a
  # crash loses everything since the last checkpoint; acks are sent once in memory).
  dir: runs/replay/data
  # When appended records are fsync'ed: every_chunk (fdatasync before any ack, one per batch of
  # chunks taken: survives kill -9 and power loss) or interval (at most every
  # fsync_interval_ms, acks after the fsync: survives kill -9; a power loss may lose the last
  # interval; fewer disk flushes).
  fsync: every_chunk
  # With fsync: interval, the longest wait before an fsync, 1..60000 ms.
  fsync_interval_ms: 100
  # A log segment is closed and a new one started at this size, 1..4096 MiB.
  segment_mb: 64

checkpoint:
  # The table's checkpoint file (replay/README.md, "Checkpoint format"): restored on start when
  # it exists (and durability.dir holds no snapshot), written every period_s and on SIGINT /
  # SIGTERM. Empty: no checkpoint file (durability snapshots still follow period_s).
  path: runs/replay/table.ckpt
  # Seconds between checkpoints, > 0.
  period_s: 300
