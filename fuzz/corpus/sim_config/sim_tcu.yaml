# The default plant (deploy/config/sim.yaml) with the OEM-style source: a load-dependent TCU
# shift schedule instead of the fuel-optimal rule (fleet_sim/README.md, "The source policy").
#   rpl eval --config deploy/config/sim_tcu.yaml --policy baseline
source_policy:
  gear: tcu
