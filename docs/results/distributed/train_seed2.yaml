# rpl train --config docs/results/distributed/train_seed2.yaml --out runs/train_s2  (rpl_small.yaml, 60 cycles, seed 2)
agent: rpl
cycles: 60
learn_every_steps: 250
updates_per_learn: 1
batch_transitions: 1024        # paper: 3072
sequence_length: 16
replay_max_sequences: 20000
min_replay_sequences: 100
critic_loss_threshold: 0.1
final_eval_runs: 5
final_eval_cycles: [ftp75+hudds, artemis_urban, wltc3b_hd]
checkpoint_every: 10
seed: 2
mpo:
  hidden_sizes: [128, 128]     # paper: 3 x 256
  num_samples: 20              # paper: 40
  discount: 0.95               # paper: 0.99
  epsilon_mean: 0.001          # paper: 0.1
  initial_std: 0.011           # residual torque exploration: 0.011 x 5,000 N*m
