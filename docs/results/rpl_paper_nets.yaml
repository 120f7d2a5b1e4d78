# RPL agent with the paper's network, sample and batch sizes (Table 1: 3 x 256, M = 40,
# batch 3,072) and this project's RPL settings (gamma 0.95, epsilon_mean 0.001, residual
# torque std 0.011). 80 training cycles.
# rpl train --config docs/results/rpl_paper_nets.yaml --out runs/rpl_paper_nets
agent: rpl
cycles: 80
learn_every_steps: 250
updates_per_learn: 1
batch_transitions: 3072
sequence_length: 16
replay_max_sequences: 200000
min_replay_sequences: 100
critic_loss_threshold: 0.1
gate_test: absolute            # the learner before docs/results.md's residual agent
gate_min_updates: 0
final_eval_runs: 25
final_eval_cycles: [ftp75+hudds, artemis_urban, wltc3b_hd]
checkpoint_every: 10
seed: 1
mpo:
  gear_residual: summed        # the paper's
  hidden_sizes: [256, 256, 256]
  num_samples: 40
  discount: 0.95
  epsilon_mean: 0.001
  initial_std: 0.011
# The plant these runs were made on: the paper's setting (deploy/config/sim_paper.yaml).
sim:
  observation: paper
  grade_profile: ""
  engine:
    torque_buildup_slow_s: 0
    torque_buildup_fast_s: 0
  transmission:
    shift_model: ideal
  source_policy:
    gear: fuel_optimal
    model: "true"
  safety:
    arbitration: false
  reward:
    tracking: linear
    w_accel: 4.0
    w_torque: 0.05
    w_fuel: 0.5
    w_gear: 0.03
    w_power_reserve: 0.005
    w_corridor: 0
    w_collision: 0
  fleet:
    mass_kg: []
    rolling_resistance: []
    drag_coefficient: []
    grade_profiles: []
