# The hidden truth of system identification's acceptance (issue 16): a plant whose constants differ from auv8.yaml
# by up to ±30 % (damping, added mass), +1.5 % of displaced volume and about a millimetre of centre of buoyancy.
# The controller keeps its vehicle file; only the plant changes (docs/plant.md). `vehicle: auv8` makes the plant
# auv8.yaml with these changes whatever file the controller flies with (--vehicle identified.yaml flies the same
# plant; without it the changes would apply to the identified file again). One definition, used by
#   python -m sim run identification --overlay sim/overlays/identification_truth.yaml --out DIR
# tests/test_identify.py (the offline acceptance), tests/test_identification_ros.py (the ROS path) and
# tests/test_identification_closed_loop.py (simulation1 with the identified file against the unmodified one).
plant:
  vehicle: auv8
  physics:
    cdl: {scale: [1.25, 0.8, 1.2, 0.8, 1.2, 0.75]}
    cdq: {scale: [0.8, 1.25, 0.8, 1.2, 0.8, 1.3]}
    added_mass: {scale: [1.3, 0.75, 1.25, 0.8, 1.3, 0.7]}
    volume: {scale: 1.015}
    rb: {offset: [0.0009, -0.0006, -0.0003]}   # m
