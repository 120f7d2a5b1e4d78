# rpl fleet up --config docs/results/fleet/fleet_twin.yaml --actors 2 --vehicles-per-actor 4 --duration 900
# deploy/config/fleet.yaml with the learner's mpo.num_critics 2 (clipped double Q, docs/results.md).
# The whole system on this machine. Each section is the config of one component (the keys of
# deploy/config/replay.yaml, learner.yaml and actor.yaml); the fleet sets the addresses, ids,
# DDS domain, agent, observation (replay.observation, learner.sim.observation,
# actor.sim.observation) and tls sections itself (setting them here is an error): by default mutual
# TLS with dev-mode certificates made under OUT/certs (`rpl fleet up --fleet NAME` names the
# fleet, default local; `--insecure`: plaintext; docs/security.md). Unknown keys are rejected by the
# component that reads them, naming the generated file in OUT/config/.
#
# These settings are sized for a 2-core machine, after docs/results/default_rpl.yaml (small
# networks, batch 1,024 transitions); deploy/config/train_rpl.yaml has the paper's.

out_dir: runs/fleet          # configs, logs, checkpoints, policy versions, fleet.json
agent: rpl                   # rpl | rl, for every component
observation: eco_assist      # eco_assist | paper: the agents' state, for every component
dds:
  domain_id: 0               # the fleet's DDS domain (CYCLONEDDS_URI picks the transport)

replay:
  sequence_length: 16
  discount: 0.99               # the learner's mpo.discount
  table:
    max_size: 20000
  rate_limiter:
    min_size_to_sample: 100
    # ~ docs/results/default_rpl.yaml's ratio: four updates of 1,024 transitions (64 sequences
    # each) per 250 steps a vehicle drives (about 16 sequences): 16 sampled sequences per
    # inserted one.
    samples_per_insert: 16
    error_buffer: 400

learner:
  batch_transitions: 1024
  sequence_length: 16
  publish_every_updates: 50
  checkpoint_every_updates: 500
  critic_loss_threshold: 0.1  # beta of the relative gate test (learner/learner_core.h)
  gate_min_updates: 500
  seed: 1
  mpo:                          # docs/results/default_rpl.yaml's
    hidden_sizes: [128, 128]
    num_samples: 20
    discount: 0.99
    epsilon_mean: 0.001
    initial_std: 0.2
    gear_residual: prior        # the actors record source-only steps under the same head
    num_critics: 2              # clipped double Q

actor:
  chunk_steps: 25
  routes: [ftp75+hudds]
  noise: true
  eval_every_episodes: 2     # every other drive: the policy's mode on the noise-free route
  realtime_factor: 0         # as fast as the CPU allows; 1 = real time
  seed: 1
  # Each actor keeps the last policy version it applied in STATE_DIR/<actor id> (default
  # OUT/actors/<actor id>) and drives it again after a restart (actor.yaml, state_dir).
  # state_dir: runs/fleet/actors

prometheus:
  enabled: false             # or pass --prometheus
  listen_address: 127.0.0.1:9090
