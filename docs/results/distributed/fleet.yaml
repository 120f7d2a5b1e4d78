# The distributed path on rpl train's protocol, for the comparison in docs/results.md:
#   rpl fleet up --config docs/results/distributed/fleet.yaml --actors 1 --vehicles-per-actor 1 \
#     --out runs/distributed
# One truck (the default vehicle, no per-vehicle variation) alternates a noisy FTP-75+HUDDS
# training drive and a noise-free evaluation drive with the policy's mode, as rpl train does
# after each training cycle; 60 of each. The learner has the settings of
# docs/results/rpl_small.yaml, and the replay's rate limiter keeps rpl train's ratio of updates
# to experience: one update of 69 sequences (1,024 transitions) per 250 steps, i.e. per ~16.7
# inserted sequences (4.14 samples per insert).
out_dir: runs/distributed
agent: rpl

replay:
  sequence_length: 16
  discount: 0.95
  table:
    max_size: 20000
    seed: 1
  rate_limiter:
    min_size_to_sample: 100
    samples_per_insert: 4.14
    error_buffer: 100

learner:
  batch_transitions: 1024
  sequence_length: 16
  publish_every_updates: 10
  checkpoint_every_updates: 1000
  critic_loss_threshold: 0.1
  seed: 1
  mpo:
    hidden_sizes: [128, 128]
    num_samples: 20
    discount: 0.95
    epsilon_mean: 0.001
    initial_std: 0.011

actor:
  chunk_steps: 25
  routes: [ftp75+hudds]
  noise: true
  eval_every_episodes: 2
  max_episodes: 120
  realtime_factor: 0
  seed: 1
