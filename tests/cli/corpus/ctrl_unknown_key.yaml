vehicle: ../../../problems/vehicles/tjff.yaml
trim:
  mode: hover_water
  depht: 1.0
