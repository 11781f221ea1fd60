vehicle: ../../../problems/vehicles/tjff.yaml
trim:
  mode: hover_water
  depth: 1.0
closed_loop:
  duration: .nan
  perturbation: {phi_deg: 5}
