# RL agent from scratch, the settings behind docs/results.md (small networks).
# rpl train --config docs/results/rl_small.yaml --out runs/rl_small
agent: rl
cycles: 100
learn_every_steps: 250
updates_per_learn: 1
batch_transitions: 1024        # paper: 3072
sequence_length: 16
replay_max_sequences: 20000
min_replay_sequences: 100
final_eval_runs: 25
final_eval_cycles: [ftp75+hudds, artemis_urban, wltc3b_hd]
checkpoint_every: 10
seed: 1
mpo:
  gear_residual: summed        # the paper's
  hidden_sizes: [128, 128]     # paper: 3 x 256
  num_samples: 20              # paper: 40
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
