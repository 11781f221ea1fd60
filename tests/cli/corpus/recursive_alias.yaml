vehicle: vehicles/tjff.yaml
duration: &d
  x: *d
