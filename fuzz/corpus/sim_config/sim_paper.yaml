# The paper's setting (Kerbel et al. 2022), as the first versions of this simulator modelled it:
# instantaneous shifts, no torque build-up lag, the source inverting eq. (6) with the truck's
# own parameters and the grade, the paper's state s = [V_e, A_e, A_des, n_g], one 9,070 kg
# truck on a flat road, eq. (2)'s linear reward without the corridor and collision prices, no
# arbitration. It differs from those versions only by the standstill fix (the source holds a
# stopped truck instead of asking for rolling-resistance torque; fleet_sim/README.md).
#   rpl eval --config deploy/config/sim_paper.yaml --policy baseline --cycle ftp75+hudds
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
