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
# The residual gate (learner/learner_core.h): applied once the moving average of the critic's
# unexplained share of its targets' variance (gate_test: relative; absolute: the paper's loss)
# is below beta, and not before gate_min_updates updates (five target periods).
critic_loss_threshold: 0.1 # beta
critic_loss_ema_rate: 0.05
gate_min_updates: 500
gate_test: relative
train_vehicles: 1          # trucks driving the training route at once (the paper's ratio per truck)
eval_runs: 3               # noise-free evaluation runs after each cycle (one per grade profile)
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
  decision_steps: 1           # the policy decides every N plant steps and holds (policy/acting.h)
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
  num_critics: 1              # 2: clipped double Q (the smaller of two target critics)
  reward_center: 0            # subtracted from every reward (e.g. the source's mean, -0.23)
  max_grad_norm: 40
  initial_std: 0.2
  initial_keep_gear_logit: 2.0  # summed head only
  gear_residual: prior        # prior (bias-free) | summed (the paper's u_g,s + u_g,r)
  source_gear_logit: 3.0      # kappa: the source prior's logit on the source's gear change
  gear_temperature: 0.5       # the gear E-step's temperature in critic RMS errors: the price of
                              # leaving the source is kappa x gear_temperature critic errors
  min_gear_temperature_scale: 0.01  # the critic error's floor there, Q units
  min_temperature: 0.001      # floors of eta and of the M-step multipliers
  min_alpha: 0.001
  min_std: 0.01
  max_std: 1.0
sim: {}                       # simulator settings, as in deploy/config/sim.yaml
