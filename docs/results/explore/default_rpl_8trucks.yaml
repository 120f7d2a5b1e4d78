# default_rpl.yaml with 8 training trucks at 2 updates per learn (the same updates per cycle: half the replay ratio).
# rpl train --config docs/results/explore/default_rpl_8trucks.yaml --seed S --out runs/results/default_rpl_8trucks_sS (S = 1, 3);
# docs/results.md, "What the drift is not".
# Two cores: 4 trucks at once, small networks (docs/results.md says why and what the paper's
# sizes cost).
agent: rpl
cycles: 80
learn_every_steps: 250
updates_per_learn: 2          # 8 trucks: the same updates per cycle as 4 trucks x 4
batch_transitions: 1024       # paper: 3072
sequence_length: 16
replay_max_sequences: 50000
min_replay_sequences: 100
critic_loss_threshold: 0.1    # beta, on the relative test (learner/learner_core.h)
gate_min_updates: 500
gate_test: relative
train_vehicles: 8
eval_runs: 3
select_max_accel_rmse: 0.45
select_max_shift_ratio: 1.3
final_eval_runs: 25
final_eval_cycles: [ftp75+hudds, artemis_urban, wltc3b_hd]
checkpoint_every: 10
seed: 1
mpo:
  hidden_sizes: [128, 128]    # paper: 3 x 256
  num_samples: 20             # paper: 40
  discount: 0.99
  epsilon_mean: 0.001         # paper: 0.1
  initial_std: 0.2            # residual torque exploration: 0.2 x 5,000 N*m
  gear_residual: prior
  source_gear_logit: 3.0
  gear_temperature: 0.5
sim: {}
