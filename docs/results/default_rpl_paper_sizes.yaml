# What a training cycle costs at the paper's sizes (Table 1): bias-free RPL on the default plant (deploy/config/sim.yaml: AMT, nominal-model source with
# observer, eco-assist state, a 7-15 t fleet on flat/rolling/hilly routes, the headway corridor).
# rpl train --config docs/results/default_rpl_paper_sizes.yaml --out runs/paper_sizes
# 4 trucks at once, each at the paper's ratio of one update per 250 steps.
agent: rpl
cycles: 2
learn_every_steps: 250
updates_per_learn: 1          # the paper's
batch_transitions: 3072       # the paper's
sequence_length: 16
replay_max_sequences: 50000
min_replay_sequences: 100
critic_loss_threshold: 0.1    # beta, on the relative test (learner/learner_core.h)
gate_min_updates: 500
gate_test: relative
train_vehicles: 4
eval_runs: 3
select_max_accel_rmse: 0.45
select_max_shift_ratio: 1.3
final_eval_runs: 1
final_eval_cycles: [ftp75+hudds]
checkpoint_every: 10
seed: 1
mpo:
  hidden_sizes: [256, 256, 256]  # the paper's
  num_samples: 40             # the paper's
  discount: 0.99
  epsilon_mean: 0.001         # paper: 0.1
  initial_std: 0.2            # residual torque exploration: 0.2 x 5,000 N*m
  gear_residual: prior
  source_gear_logit: 3.0
  gear_temperature: 0.5
sim: {}
