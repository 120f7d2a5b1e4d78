# rpl train --config deploy/config/train_rpl.yaml --out runs/rpl
# The paper's settings (Table 1). Every key is optional; these are the defaults.
agent: rpl                 # rpl | rl
train_cycle: ftp75+hudds   # noisy training route
eval_cycle: ftp75+hudds    # noise-free evaluation after each cycle
train_noise: true
cycles: 100
learn_every_steps: 250
updates_per_learn: 1
batch_transitions: 3072
sequence_length: 16        # 15 transitions per replayed sequence
replay_max_sequences: 200000
min_replay_sequences: 100
critic_loss_threshold: 0.1 # beta: the residual is applied once the critic loss EMA is below
critic_loss_ema_rate: 0.05
checkpoint_every: 5
final_eval_runs: 25
final_eval_cycles: [ftp75+hudds, artemis_urban, wltc3b_hd]
seed: 1
controller:
  rl_torque_scale_nm: 25000   # wheel torque per unit action, RL agent
  rpl_torque_scale_nm: 5000   # residual wheel torque per unit action, RPL agent
  speed_scale_mps: 30
  accel_scale_mps2: 2
  source_torque_scale_nm: 20000
mpo:
  hidden_sizes: [256, 256, 256]
  actor_learning_rate: 5.0e-5
  critic_learning_rate: 1.0e-4
  dual_learning_rate: 0.01
  discount: 0.99
  retrace_lambda: 0.9
  num_samples: 40
  epsilon: 0.1
  epsilon_mean: 0.1
  epsilon_std: 0.001
  epsilon_gear: 0.1
  initial_temperature: 1.0
  initial_alpha_mean: 1.0
  initial_alpha_std: 10.0
  initial_alpha_gear: 1.0
  target_update_period: 100
  max_grad_norm: 40
  initial_std: 0.2
  initial_keep_gear_logit: 2.0
  min_std: 0.01
  max_std: 1.0
sim: {}                       # simulator settings, as in deploy/config/sim.yaml
